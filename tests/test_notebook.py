"""The example notebook runs end to end (its default: a tiny sticky-gas run)."""

import os
from pathlib import Path

import nbformat
from nbclient import NotebookClient

NOTEBOOK = Path(__file__).resolve().parents[1] / "experiments" / "example.ipynb"


def test_example_notebook_executes(monkeypatch):
    # the kernel imports granjax from this checkout whatever the install does
    root = str(NOTEBOOK.parents[1])
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")])))
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    notebook.cells[1].source = "DATASET = None\nN, REALIZATIONS, TIMES = 400, 2, (5.0, 20.0, 60.0)"
    NotebookClient(notebook, timeout=300, kernel_name="python3",
                   resources={"metadata": {"path": str(NOTEBOOK.parent)}}).execute()
    outputs = [output for cell in notebook.cells if cell.cell_type == "code" for output in cell.outputs]
    assert not [output for output in outputs if output.output_type == "error"]
    text = "".join(output.get("text", "") for output in outputs if output.output_type == "stream")
    assert "<rho^2> ~ t^(" in text
    assert any("image/png" in output.get("data", {}) for output in outputs)
