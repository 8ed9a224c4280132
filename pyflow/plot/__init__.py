"""The paper's figures from an ensemble store:
``python -m pyflow.plot FIGURE STORE.h5 [options] -o OUT.png|pdf``
(``python -m pyflow.plot --list`` names them).

Particles are drawn as disks of their real diameters, with the walls and the obstacle
to scale; lengths are in mean diameters (sigma-bar) and times in t0 = zeta sigma^2/eps.
Each figure function (particles, ensemble_figs) takes the store(s), the Options and
an optional matplotlib Axes to draw into; the figures never use pyplot, so importing
pyflow.plot leaves a notebook's backend alone.  A store that lacks what a figure needs
raises PlotError naming what is missing.
"""
from __future__ import annotations

import math
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

from .. import store
from .ensemble_figs import fig_anisotropy, fig_drag, fig_drag_velocity, fig_flow_fraction
from .errors import PlotError
from .fields_figs import fig_fields
from .particles import (fig_d2min, fig_displacement, fig_energy, fig_neighbor_change,
                        fig_nonaffine)

__all__ = ["FIGURES", "MULTI", "Options", "PlotError", "render", "draw", "main"]


@dataclass
class Options:
    task: str | None = None
    t0: float | None = None
    lag: float | None = None
    scale: float = 1.0
    r_cut: float | None = None
    dr: float = 0.2
    lags: tuple[float, ...] | None = None
    title: str | None = None
    labels: tuple[str, ...] | None = None
    select: dict | None = None          # {parameter: allowed values} for ensemble figures
    pool: bool = False                  # merge the cells of several stores
    dpi: float = 150.0
    cell: int | None = None             # the fields figure: the store's cell number
    spacing: float = 1.0                # the fields figure: box side


FIGURES = {
    "displacement": fig_displacement,
    "d2min": fig_d2min,
    "neighbor-change": fig_neighbor_change,
    "nonaffine": fig_nonaffine,
    "anisotropy": fig_anisotropy,
    "flow-fraction": fig_flow_fraction,
    "energy": fig_energy,
    "drag": fig_drag,
    "drag-velocity": fig_drag_velocity,
    "fields": fig_fields,
}
#: figures drawn from whole ensembles; they accept several stores (one set of lines each)
MULTI = {"flow-fraction", "drag", "drag-velocity"}


def _options(figure: str, options: dict) -> Options:
    if figure not in FIGURES:
        raise PlotError(f"unknown figure {figure!r}: one of {', '.join(FIGURES)}")
    opt = Options(**options)
    if not (isinstance(opt.dpi, (int, float)) and math.isfinite(opt.dpi)
            and 20 <= opt.dpi <= 1200):
        raise PlotError(f"--dpi {opt.dpi!r}: allowed range 20 to 1200")
    return opt


def draw(figure: str, store_path, ax=None, **options):
    """Draw `figure` from the store (or, for MULTI figures, a list of stores) into the
    matplotlib Axes `ax` (a new Figure when None); returns the Figure."""
    opt = _options(figure, options)
    paths = list(store_path) if isinstance(store_path, (list, tuple)) else [store_path]
    if len(paths) > 1 and figure not in MULTI:
        raise PlotError(f"figure {figure!r} draws one store; several are allowed only for "
                        f"{', '.join(sorted(MULTI))}")
    with ExitStack() as stack:
        enss = []
        for sp in paths:
            try:
                enss.append(stack.enter_context(store.open(sp)))
            except (OSError, store.StoreError) as exc:
                raise PlotError(f"cannot read {sp}: {exc}") from None
        return FIGURES[figure](enss if figure in MULTI else enss[0], opt, ax)


def render(figure: str, store_path, out, **options) -> Path:
    """Draw `figure` (see draw) into the file `out` (.png or .pdf)."""
    out = Path(out)
    if out.suffix.lower() not in (".png", ".pdf"):
        raise PlotError(f"-o {out}: the output must end in .png or .pdf")
    opt = _options(figure, options)
    fig = draw(figure, store_path, **options)
    fig.tight_layout()
    fig.savefig(out, dpi=opt.dpi)
    return out


def main(argv=None) -> int:
    from .cli import main as cli_main
    return cli_main(argv)
