"""Policies: heightmaps in, a primitive out. They never know whether the cell is simulated or real.

A policy named N lives in the module twin/policies/N.py and registers its factory with
`register_policy("N")`. `make_policy` imports only the module it needs, so the heuristic policy
never pays for importing torch.
"""

from __future__ import annotations

import importlib
import pkgutil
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


def policy_names() -> list[str]:
    """Every policy the package ships (one module each)."""
    return sorted(info.name for info in pkgutil.iter_modules(__path__) if info.name != "base")


def make_policy(name: str, **options: Any) -> Policy:
    if name not in policy_names():
        raise ConfigError(f"unknown policy {name!r}; expected one of {policy_names()}")
    importlib.import_module(f"twin.policies.{name}")
    return _FACTORIES[name](**options)


__all__ = ["Decision", "Policy", "make_policy", "policy_names", "register_policy"]
