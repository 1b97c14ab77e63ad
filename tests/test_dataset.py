"""granjax.dataset: provenance attributes, atomic netCDF writes, reading back."""

import os

import numpy as np
import pytest
import xarray as xr

from granjax import dataset
from granjax.errors import InputError
from granjax import GranularGas, StickyGas
from granjax.restitution import velocity_dependent


def small() -> xr.Dataset:
    ds = xr.Dataset(
        dict(rho2=(("realization", "time"), np.array([[1.0, np.nan], [2.0, 3.0]]), dict(units="1")),
             collisions=(("realization", "time"), np.array([[0, 5], [0, 2**40]], np.int64))),
        coords=dict(realization=("realization", np.arange(2), dict(long_name="realization", units="1")),
                    time=("time", [0.0, 1.5], dict(long_name="time", units="t0"))),
    )
    ds.attrs = dataset.provenance(StickyGas(), command="test", wall_time=0.25, n=4, times=[0.0, 1.5], seed=None)
    return ds


def test_provenance_attributes():
    attrs = dataset.provenance(GranularGas(velocity_dependent(0.5, 0.001, np.inf)), n=8, flag=True)
    for key in ("Conventions", "title", "source", "history", "references", "jax_version", "jaxlib_version",
                "device", "x64", "granjax_version"):
        assert attrs[key], key
    assert attrs["model"] == "granular" and attrs["r0"] == 0.5 and attrs["sigma"] == np.inf
    assert attrs["n"] == 8 and attrs["flag"] == "true" and attrs["wall_time_s"] == "none"
    assert attrs["history"].endswith(": granjax.simulate")
    assert all(isinstance(value, (str, np.generic, np.ndarray)) for value in attrs.values())


def test_round_trip(tmp_path):
    ds = small()
    path = dataset.write_netcdf(ds, tmp_path / "a.nc")
    back = dataset.open_dataset(path)
    xr.testing.assert_identical(ds, back)
    assert back.collisions.dtype == np.int64 and back.collisions[1, 1] == 2**40
    assert back.attrs["seed"] == "none" and back.attrs["history"].endswith(": test")
    assert os.listdir(tmp_path) == ["a.nc"]
    mask = os.umask(0)
    os.umask(mask)
    assert os.stat(path).st_mode & 0o777 == 0o666 & ~mask


def test_existing_file_needs_overwrite(tmp_path):
    path = tmp_path / "a.nc"
    path.write_bytes(b"old")
    with pytest.raises(InputError, match="exists"):
        dataset.write_netcdf(small(), path)
    assert path.read_bytes() == b"old"
    dataset.write_netcdf(small(), path, overwrite=True)
    assert dataset.open_dataset(path).rho2.shape == (2, 2)


def test_crash_while_writing_leaves_nothing_half_written(tmp_path, monkeypatch):
    def crash(self, path, **kwargs):
        with open(path, "wb") as handle:
            handle.write(b"\x89HDF half")
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", crash)
    with pytest.raises(RuntimeError, match="disk on fire"):
        dataset.write_netcdf(small(), tmp_path / "new.nc")
    assert os.listdir(tmp_path) == []
    old = tmp_path / "old.nc"
    old.write_bytes(b"previous")
    with pytest.raises(RuntimeError):
        dataset.write_netcdf(small(), old, overwrite=True)
    assert old.read_bytes() == b"previous" and os.listdir(tmp_path) == ["old.nc"]


def test_bad_paths(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        dataset.write_netcdf(small(), tmp_path / "missing" / "a.nc")
    with pytest.raises(InputError, match="is a directory"):
        dataset.write_netcdf(small(), tmp_path, overwrite=True)
    with pytest.raises(InputError, match="no such file"):
        dataset.open_dataset(tmp_path / "none.nc")
    (tmp_path / "junk.nc").write_text("not netcdf")
    with pytest.raises(InputError, match="not a readable netCDF"):
        dataset.open_dataset(tmp_path / "junk.nc")


def test_attribute_values():
    assert dataset.attribute_value(None) == "none"
    assert dataset.attribute_value(False) == "false"
    assert dataset.attribute_value(3).dtype == np.int64
    assert dataset.attribute_value(0.1) == np.float64(0.1)
    np.testing.assert_array_equal(dataset.attribute_value((1.0, 2.0)), [1.0, 2.0])
    assert dataset.attribute_value({"a": 1}) == "{'a': 1}"
