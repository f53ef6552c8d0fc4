"""The progress bar of ``pdnsm run`` (over steps) and ``pdnsm sweep`` (over runs): one tqdm setup.

A bar is shown only when asked for and someone can see it: on a terminal (stderr) or in a notebook
(tqdm's widget). Otherwise, and without tqdm, :func:`progress_bar` gives None and the caller shows
nothing.
"""

from __future__ import annotations

import sys
from typing import Any, Optional

__all__ = ["progress_bar", "show_steps"]


def progress_bar(total: int, enabled: bool, *, initial: int = 0, unit: str = "step", desc: Optional[str] = None) -> Any:
    """A tqdm bar over ``total`` items (``initial`` of them already done), or None."""
    if not enabled:
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        return None
    if "ipykernel" not in sys.modules and not sys.stderr.isatty():
        return None
    return tqdm(total=total, initial=initial, unit=unit, desc=desc, dynamic_ncols=True, leave=True)


def show_steps(bar: Any, model: Any) -> None:
    """A run's bar (or None) at the model's step, with its load (kN), broken bonds and substructures."""
    if bar is None:
        return
    bar.update(model.step - bar.n)
    bar.set_postfix(
        load=f"{model.load / 1e3:.3f}kN",
        broken=model.broken_bonds,
        subs=model.n_substructures,
        refresh=False,
    )
