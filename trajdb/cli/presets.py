"""``trajdb presets``: the shipped setups, grids and sweeps."""

from __future__ import annotations


def _cmd_presets(args):
    from trajdb.paths import presets_text

    print(presets_text())
