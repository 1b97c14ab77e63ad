"""granjax.dataset: provenance attributes, atomic netCDF writes, reading back."""

import datetime
import os

import jax
import jaxlib
import numpy as np
import pytest
import xarray as xr

import granjax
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
    gas = GranularGas(velocity_dependent(0.5, 0.001, np.inf))
    before = datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0)
    attrs = dataset.provenance(gas, n=8, flag=True)
    after = datetime.datetime.now(datetime.timezone.utc)
    assert attrs["Conventions"] == "CF-1.10"
    assert attrs["title"] == "granjax simulation of the granular gas on a ring"
    assert attrs["source"].startswith(f"granjax {granjax.__version__} ")
    assert attrs["granjax_version"] == granjax.__version__
    assert attrs["jax_version"] == jax.__version__ and attrs["jaxlib_version"] == jaxlib.__version__
    assert attrs["device"].startswith(f"{jax.default_backend()}: {len(jax.devices())} x ")
    assert attrs["x64"] == "true"  # the conftest switches float64 on
    assert "Phys. Rev. E 79, 021303 (2009)" in attrs["references"]
    assert attrs["model"] == "granular" and attrs["r0"] == 0.5 and attrs["sigma"] == np.inf
    assert attrs["delta"] == 0.001
    assert attrs["n"] == 8 and attrs["flag"] == "true" and attrs["wall_time_s"] == "none"
    stamp, command = attrs["history"].split(": ", 1)
    assert command == "granjax.simulate"
    stamp = datetime.datetime.strptime(stamp, "%Y-%m-%dT%H:%M:%SZ").replace(tzinfo=datetime.timezone.utc)
    assert before <= stamp <= after  # the time of the call, in UTC
    for key, value in {**gas.describe(), **gas.provenance()}.items():  # every model parameter is there
        assert str(attrs[key]) == str(dataset.attribute_value(value)), key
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
    xr.testing.assert_equal(dataset.open_dataset(path), small())  # the new data replaced the old bytes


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
    assert dataset.attribute_value(3).dtype == np.int64 and dataset.attribute_value(3) == 3
    assert dataset.attribute_value(np.True_) == "true" and dataset.attribute_value("x") == "x"
    assert dataset.attribute_value(0.1) == np.float64(0.1)
    np.testing.assert_array_equal(dataset.attribute_value((1.0, 2.0)), [1.0, 2.0])
    assert dataset.attribute_value({"a": 1}) == "{'a': 1}"
