"""The shipped scenarios, addressable by name: `tasknet up paper` is `tasknet up scenarios/paper.toml`."""

from __future__ import annotations

from pathlib import Path


def shipped() -> dict[str, Path]:
    """Name -> file of every scenario shipped with tasknet."""
    here = Path(__file__).resolve().parent
    return {p.stem: p for p in sorted(here.glob("*.toml"))}
