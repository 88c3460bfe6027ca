"""The shipped agents: the bundles installed with the package (``edt_lab/models``), found by their names.

Every shipped agent is a bundle of :mod:`edt_lab.agents.agent` (``NAME.zip``, its config ``NAME.json`` and, when it
normalises observations, ``NAME_vecnormalize.npz``), package data of ``edt_lab``: a ``pip install`` (editable or not)
holds them, and the checkout's ``models/`` is a link to the same folder.  A command that takes a model takes a
shipped agent's name as well (``edt-eval env --policy residual-decoupling-saturated``, ``edt-eval benchmark``):
:func:`resolve_agent` turns a name into the bundle's path and leaves anything else as it was given.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["MODELS", "resolve_agent", "shipped_agent", "shipped_agents"]

#: The folder of the shipped bundles (package data of ``edt_lab``).
MODELS = Path(__file__).resolve().parent.parent / "models"


def shipped_agents() -> list[str]:
    """The names of the shipped agents (each ``NAME.zip`` of :data:`MODELS` with its ``NAME.json``), sorted."""
    if not MODELS.is_dir():
        return []
    return sorted(p.stem for p in MODELS.glob("*.zip") if p.with_suffix(".json").is_file())


def shipped_agent(name: str) -> Path:
    """The path of the shipped agent ``name`` (``ValueError`` naming the shipped ones if there is none)."""
    if not isinstance(name, str):
        raise TypeError(f"name must be a string, got {type(name).__name__}")
    names = shipped_agents()
    if name not in names:
        raise ValueError(f"no shipped agent {name[:80]!r}; the shipped agents: {', '.join(names)}")
    return MODELS / f"{name}.zip"


def resolve_agent(spec: str) -> str:
    """``spec`` itself, or the path of the shipped agent it names (a name without ``.zip`` and ``/``; a name with
    ``{scenario}``, ``residual-decoupling-{scenario}``, gives the template of the shipped bundles' paths)."""
    if not isinstance(spec, str) or spec.endswith(".zip") or "/" in spec:
        return spec
    if "{scenario}" in spec or spec in shipped_agents():
        return str(MODELS / f"{spec}.zip")
    return spec
