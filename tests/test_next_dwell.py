"""The estimator's next pose, one call (:meth:`~sinsbench.estimators.base.Estimator.next_dwell`)
for the session, the replay and a record per dwell: the plan's fit takes the turn the gyros
measured through the slew and begins the dwell; a single-pose estimator takes no later dwell."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from bench.plans import MountCase, mount_spec, slewed_session
from sinsbench.core.countdown import Countdown
from sinsbench.estimators import make_estimator
from sinsbench.estimators.dwells import PlanEstimator, run_on_dwells

STAGE = 20.0


def test_the_plans_next_dwell_takes_the_measured_turn_and_a_single_pose_refuses_it() -> None:
    spec, plan = mount_spec(MountCase("t", "flip", 1.0, "bearing"))  # 1° off square: the measured turn matters
    spec = replace(spec, rate_hz=25.0)
    recs, turns, _ = slewed_session(spec, plan, 3, "bearing", STAGE, STAGE)
    assert turns[1] is not None
    data = [(r.dv_raw, r.dth_raw) for r in recs]

    def fit(measured: bool) -> np.ndarray:
        est = PlanEstimator(spec.lab, spec.site, spec.dt, Countdown(plan.total_stages, STAGE), plan)
        e = run_on_dwells(est, data, STAGE, turns if measured else None)
        assert est.dwell == 1 and [d is None for d in est._measured] == [True, not measured]
        return np.r_[e.corrections.f_b, e.corrections.g_b]

    with_turn, without = fit(True), fit(False)
    assert not np.allclose(with_turn, without, rtol=0, atol=1e-12)  # the turn joined the fit
    single = make_estimator("paper", spec.lab, spec.site, spec.dt, Countdown())
    single.next_dwell(plan.dwells[0])  # the first dwell: accepted
    with pytest.raises(ValueError, match="single-pose only"):
        single.next_dwell(plan.dwells[1], turns[1])
