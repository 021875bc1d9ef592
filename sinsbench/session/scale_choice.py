"""The scale choice of a plan session: whether the accelerometers' ``S±`` a plan fit observed go to
0x2100 subs 1–6 with 0x2300 (:func:`choose_scale`; ``f_b`` is then the bias alone), and what
result.json's ``scale_factors`` says of them (:func:`scale_dict`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from sinsbench.core.units import PPM
from sinsbench.estimators.base import Estimate
from sinsbench.estimators.dwells import PlanEstimate
from sinsbench.session.context import SessionContext
from sinsbench.session.writeback import ScaleWrite

__all__ = ["choose_scale", "scale_dict"]


def choose_scale(ctx: SessionContext, est: Estimate) -> tuple[Estimate, ScaleWrite | None]:
    """A plan fit that observed the ``S±`` (``lab_update``): with ``config.write_scale`` they go
    to 0x2100 with 0x2300 and the estimate's ``f_b`` is the bias alone
    (:meth:`~sinsbench.estimators.dwells.PlanEstimate.with_scale_written`); the write-back then
    writes both (:class:`~sinsbench.session.writeback.ScaleWrite`). Returns the estimate to review
    and what goes to 0x2100 (None: nothing)."""
    if not isinstance(est, PlanEstimate) or est.lab_update is None or not ctx.config.write_scale:
        return est, None
    assert ctx.lab is not None
    scale = ScaleWrite.of(est.lab_update, ctx.lab)
    out = est.with_scale_written()
    ctx.event("scale-factors", **scale_dict(scale, out, ctx.config.fold))
    return out, scale


def scale_dict(scale: ScaleWrite, est: Estimate | None, fold: bool) -> dict[str, Any]:
    """result.json's ``scale_factors``: per ``S±`` of 0x2100 subs 1–6 the value before, the new
    one, the change and its 1σ in ppm, observed or not; and that ``f_b`` is the bias only
    (``fold``: stored with the folded biases)."""
    assert isinstance(est, PlanEstimate)
    rel = np.r_[est.scale_pos, est.scale_neg]
    sig = np.r_[est.scale_pos_sigma, est.scale_neg_sigma]
    rows = []
    for i, name in enumerate(f"{p} {a}" for p in ("S+", "S-") for a in "XYZ"):
        old, new = scale.old[i], scale.new[i]
        rows.append(
            {
                "name": name,
                "sub": i + 1,
                "previous": old,
                "new": new,
                "change_ppm": (new / old - 1.0) / PPM,
                "estimate_ppm": float(rel[i]) / PPM,
                "sigma_ppm": float(sig[i]) / PPM,
                "observable": bool(est.scale_observable[i]),
            }
        )
    # stored only by --fold (the S± stored with the folded biases); else RAM until a power-up
    return {"object": "0x2100 subs 1-6", "f_b": "bias only", "stored": fold, "terms": rows}
