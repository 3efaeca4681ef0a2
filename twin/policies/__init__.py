"""Policies: heightmaps in, a primitive out. They never know whether the cell is simulated or real.

Each policy module registers a factory under a name with `register_policy`; `make_policy` builds one.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from twin.errors import ConfigError
from twin.policies.base import Decision, Policy

_FACTORIES: dict[str, Callable[..., Policy]] = {}


def register_policy(name: str) -> Callable[[Callable[..., Policy]], Callable[..., Policy]]:
    def decorator(factory: Callable[..., Policy]) -> Callable[..., Policy]:
        _FACTORIES[name] = factory
        return factory

    return decorator


def make_policy(name: str, **options: Any) -> Policy:
    _load_builtin_policies()
    if name not in _FACTORIES:
        raise ConfigError(f"unknown policy {name!r}; expected one of {sorted(_FACTORIES)}")
    return _FACTORIES[name](**options)


def _load_builtin_policies() -> None:
    import importlib
    import pkgutil

    import twin.policies as package

    for info in pkgutil.iter_modules(package.__path__):
        if info.name != "base":
            importlib.import_module(f"twin.policies.{info.name}")


__all__ = ["Decision", "Policy", "make_policy", "register_policy"]
