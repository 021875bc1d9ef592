"""The typed session result and the estimators' one interface.

* ``SessionResult.to_dict()`` is the schema of ``result.json``: what a reader gets back with
  ``from_dict()`` serialises to the same bytes, for either estimator;
* a stage reports only what its estimator measured: the batch estimator has no per-stage fits, so
  it claims no tangent-frame increments and no zero 1σ (it filled them with placeholders).

What each layer may import (the review reads no profile file, the core and the estimators import no
outer layer) is tests/test_layers.py's, from the one import walk in tests/layers.py.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import sinsbench
from sinsbench.core.coefficients import CoefficientSet, Corrections
from sinsbench.core.countdown import Countdown
from sinsbench.estimators import ESTIMATORS, make_estimator
from sinsbench.estimators.base import Estimate, run_on_record
from sinsbench.files.device_profile import load_profile
from sinsbench.session.records import jsonable
from sinsbench.session.result import (
    LinkCounts,
    ReviewSummary,
    SessionResult,
    Window,
    Windows,
    WrittenResult,
)
from sinsbench.session.review import review
from sinsbench.sim.physics import simulate

from .test_paper_estimator import TACTICAL, make

PACKAGE = Path(sinsbench.__file__).parent


def _estimate(lab: CoefficientSet, name: str) -> tuple[Estimate, float]:
    spec = make(lab, "tilted", "mid-north", noise=TACTICAL)
    rec = simulate(spec, 60 + 3 * 30, 4)
    est = make_estimator(name, lab, spec.site, rec.dt, Countdown(3, 30.0, 3.0))
    return run_on_record(est, rec.dv_raw, rec.dth_raw, 60.0), rec.dt


def _dumps(doc: dict) -> str:
    return json.dumps(doc, indent=2, default=jsonable)


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_the_result_read_back_is_the_same_json(lab: CoefficientSet, name: str) -> None:
    est, _ = _estimate(lab, name)
    verdict = review(est, load_profile().review)
    r = SessionResult(
        status="written",
        message="written and verified",
        estimator=name,
        block={"name": "SINS-R1", "serial": 7, "rate_hz": 100},
        link=LinkCounts(samples=15000, emcy=[[0x1000, 1]]),
        windows=Windows([Window(0, 6000, (1, 10), (6000, 60000000))], [Window(6000, 9000, (6001, 2), (9000, 3), 0)]),
        record="records/x",
        review=ReviewSummary(verdict.go, verdict.reasons),
        written=WrittenResult(
            verdict.to_write, True, False, {"f_b_m_s2": [0.0] * 3, "g_b_rad_s": [0.0] * 3}, "new", False, False
        ),
        signal="SIGTERM",
    )
    r.set_estimate(est, verdict.to_write)
    text = _dumps(r.to_dict())
    back = SessionResult.from_dict(json.loads(text))
    assert _dumps(back.to_dict()) == text
    assert back.corrections is not None and np.array_equal(back.corrections.g_b.value, est.corrections.g_b)
    assert back.windows.stages[0].align == 0 and back.written is not None and back.written.block_holds_set == "new"
    # the keys a reader relies on, where the README says they are
    doc = json.loads(text)
    assert doc["corrections"]["f_b"]["to_write_m_s2"] == pytest.approx(list(verdict.to_write.f_b))
    assert set(doc["stages"][0]) >= {"index", "cumulative", "tv_m_s", "f_t_sigma_m_s2"}


def test_a_result_without_an_estimate_reads_back(lab: CoefficientSet) -> None:
    r = SessionResult("link-error", "no block", "batch", {}, LinkCounts(), wrong_device=True)
    doc = json.loads(_dumps(r.to_dict()))
    assert "corrections" not in doc and doc["written"] is None and doc["wrong_device"] is True
    assert SessionResult.from_dict(doc) == r


def test_a_stage_reports_only_what_its_estimator_measured(lab: CoefficientSet) -> None:
    """The batch estimator fits all the data at once: its stages (running snapshots) used to carry
    zero tangent-frame sigmas and coupling, an empty ``tv``: placeholders read as a 1σ of 0."""
    batch, _ = _estimate(lab, "batch")
    paper, _ = _estimate(lab, "paper")
    for s in batch.stages:
        assert s.fit is None
        assert np.all(np.isfinite(s.f_sigma_b)) and np.all(s.f_sigma_b > 0)  # its own, body-axis 1σ
    r = SessionResult("written", "", "batch", {}, LinkCounts())
    r.set_estimate(batch, Corrections())
    for st in r.to_dict()["stages"]:
        assert st["f_t_sigma_m_s2"] is None and st["tv_m_s"] is None and st["coupling_g_t_rad_s"] is None
    for s in paper.stages:
        assert s.fit is not None and s.fit.tv.shape == (11, 3) and np.all(s.fit.f_t_sigma > 0)
