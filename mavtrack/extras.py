"""The package's optional extras: which modules each one brings, and the one-line error a
command gives when one it needs is not installed.

The core dependencies (numpy, pymavlink, rich) are what ``mavtrack fly`` and ``mavtrack sim``
need, so a companion computer installs ``pip install mavtrack`` and no more. The rest are
extras (``pyproject.toml``): ``train`` (torch, gymnasium: ``train``, ``eval``, ``export``,
``experiment run``, the gymnasium env), ``record`` (rerun-sdk: ``--record``, the viewer,
``replay``), ``results`` (matplotlib: ``experiment report --figures``), ``ray``; ``all`` is
train, record and results.
"""

from __future__ import annotations

import importlib.util

EXTRA_MODULES: dict[str, tuple[str, ...]] = {
    "train": ("torch", "gymnasium"),
    "record": ("rerun",),
    "results": ("matplotlib",),
    "ray": ("ray",),
}
EXTRA_MODULES["all"] = tuple(m for e in ("train", "record", "results") for m in EXTRA_MODULES[e])
"""The top-level modules each extra installs (rerun-sdk's module is ``rerun``)."""


class MissingExtraError(ImportError):
    """``what`` needs an extra that is not installed; the message says how to install it."""

    def __init__(self, what: str, extra: str, module: str) -> None:
        super().__init__(
            f"{what} needs the '{extra}' extra: pip install 'mavtrack[{extra}]'",
            name=module,
        )
        self.what = what
        self.extra = extra


def extra_of(module: str) -> str | None:
    """The extra that installs ``module`` (a dotted name; its top level counts), or None."""
    top = module.partition(".")[0]
    return next((e for e, mods in EXTRA_MODULES.items() if top in mods), None)


def missing_module(extra: str, modules: tuple[str, ...] | None = None) -> str | None:
    """The first module of ``extra`` (or of ``modules``, some of them) that cannot be found,
    or None if all are installed."""
    for module in EXTRA_MODULES[extra] if modules is None else modules:
        try:
            if importlib.util.find_spec(module) is None:
                return module
        except (ImportError, ValueError):  # a broken install, or a module blocked as None
            return module
    return None


def require_extra(extra: str, what: str, modules: tuple[str, ...] | None = None) -> None:
    """Raise :class:`MissingExtraError` unless every module of ``extra`` (or just
    ``modules``, the ones ``what`` imports) is installed.

    ``what`` names the feature, e.g. ``"mavtrack train"`` or ``"mavtrack fly --record"``.
    """
    module = missing_module(extra, modules)
    if module is not None:
        raise MissingExtraError(what, extra, module)
