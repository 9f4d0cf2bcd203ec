"""Named classes a config option builds (history strategies, policies, ...), habitat-lab style.

A config names its class by a registered name (``fixed_interval``) or by a dotted path
(``mypackage.history.Reversed``), so an extension in any package needs no edit here: one
class and one yaml. Bad names and bad parameters fail with one line naming the option.
"""
from __future__ import annotations

import importlib
from typing import Any


class Registry:
    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.classes: dict[str, type] = {}

    def register(self, name: str):
        def deco(cls: type) -> type:
            self.classes[name] = cls
            return cls

        return deco

    def get(self, ref: str) -> type:
        """The class registered as ``ref``, or the one at the dotted path ``ref``."""
        if ref in self.classes:
            return self.classes[ref]
        module, _, attr = ref.rpartition(".")
        if module:
            try:
                return getattr(importlib.import_module(module), attr)
            except (ImportError, AttributeError) as e:
                raise ValueError(f"{self.kind} {ref!r} cannot be imported ({e})") from None
        raise ValueError(f"unknown {self.kind} {ref!r}; choose one of {sorted(self.classes)} or give a dotted "
                         f"class path (package.module.Class)")

    def build(self, ref: str, *args: Any, **params: Any):
        cls = self.get(ref)
        try:
            return cls(*args, **params)
        except TypeError as e:
            raise ValueError(f"bad parameters for {self.kind} {ref!r}: {e}") from None
