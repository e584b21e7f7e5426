"""One explicit registry of robot backends: name -> a factory of Stations."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from moc.errors import BackendError, ConfigError
from moc.robot.station import Station

StationFactory = Callable[..., Station]

_BACKENDS: dict[str, Callable[[], StationFactory]] = {}

# The backend jobs use when none is named (`--robot` on the command line).
DEFAULT_BACKEND = "sim"


def register_backend(name: str, loader: Callable[[], StationFactory]) -> None:
    """Register a backend; loader imports lazily so optional extras stay optional."""
    if name in _BACKENDS:
        raise ConfigError(f"robot backend {name!r} is already registered")
    _BACKENDS[name] = loader


def available_backends() -> list[str]:
    """Names of every registered backend."""
    return sorted(_BACKENDS)


def open_station(name: str = DEFAULT_BACKEND, **options: Any) -> Station:
    """Open a station of the named backend (options go to its factory, e.g. seed=)."""
    if name not in _BACKENDS:
        raise ConfigError(
            f"unknown robot backend {name!r}; valid choices: {', '.join(available_backends())}"
        )
    factory = _BACKENDS[name]()
    return factory(**options)


def _lazy(module: str, attribute: str) -> Callable[[], StationFactory]:
    """A loader importing module.attribute only when the backend is first used."""

    def load() -> StationFactory:
        try:
            factory: StationFactory = getattr(importlib.import_module(module), attribute)
        except ImportError as error:
            raise BackendError(
                f"robot backend needs {module} which failed to import ({error}); "
                "install the extra, e.g. pip install 'moc[sim]'"
            ) from error
        return factory

    return load


# The simulator is the default robot; a real arm's driver is one more line here.
register_backend("sim", _lazy("moc.sim.station", "open_sim_station"))
