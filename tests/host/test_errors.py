"""The host's errors live in one module, under HostError, each listed in its docstring's tree."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re

import orbitrig.host
from orbitrig.host import errors


def _host_modules() -> list[str]:
    return [m.name for m in pkgutil.walk_packages(orbitrig.host.__path__, "orbitrig.host.")]


def test_every_public_host_error_is_defined_in_host_errors():
    elsewhere = []
    for name in _host_modules():
        mod = importlib.import_module(name)
        for cls_name, cls in inspect.getmembers(mod, inspect.isclass):
            if issubclass(cls, BaseException) and cls.__module__ == name \
                    and not cls_name.startswith("_") and name != errors.__name__:
                elsewhere.append(f"{name}.{cls_name}")
    assert elsewhere == []


def test_each_error_is_a_host_error_in_the_tree_and_says_what_to_do():
    classes = [c for _, c in inspect.getmembers(errors, inspect.isclass)
               if issubclass(c, BaseException) and c.__module__ == errors.__name__]
    assert set(errors.__all__) == {c.__name__ for c in classes}
    tree = errors.__doc__ or ""
    for cls in classes:
        assert issubclass(cls, errors.HostError), cls
        assert re.search(rf"── {cls.__name__}\b", tree), cls
        assert (cls.__doc__ or "").strip(), cls


def test_the_names_and_bases_the_callers_rely_on():
    assert issubclass(errors.UsageError, ValueError)
    assert issubclass(errors.SensorConfigError, errors.SensorError)
    assert issubclass(errors.SensorConfigError, ValueError)
    assert issubclass(errors.BridgeTimeoutError, errors.BridgeError)
    for name in ("DriveHeartbeatLost", "DriveFault", "DriveTimeout"):
        assert issubclass(getattr(errors, name), errors.DriveError)
    fault = errors.DriveFault("drive fault 7", 7, "Overcurrent")
    assert (fault.code, fault.name, str(fault)) == (7, "Overcurrent", "drive fault 7")
