import os

os.environ.setdefault("MPLBACKEND", "Agg")

from granjax.x64 import enable_x64  # noqa: E402

enable_x64()
