"""The noise gate and the stage-to-stage consistency test: pure checks of the
gate's rules, then sessions through the real links against virtual blocks whose noise the
simulator knows (the quiet block: 50 µg/√Hz and 0.02 °/√h; the profile's spec: 75 µg/√Hz and
0.03 °/√h)."""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sinsbench.core.allan import AllanAccumulator, NoiseSpec, allan_deviation, noise_figures
from sinsbench.core.units import DEG_PER_SQRT_H, UG_PER_SQRT_HZ
from sinsbench.files.device_profile import load_profile
from sinsbench.files.tomlcheck import ConfigError
from sinsbench.session.review import noise_gate, noise_rows, stage_consistency
from sinsbench.sim.scenarios import load_scenario

from .test_console_live import phases, session_run
from .test_session import SHORT, ZERO

DT = 0.005
SPEC = NoiseSpec()  # the shipped profile's
N_F, N_G = 50.0 * UG_PER_SQRT_HZ, 0.02 * DEG_PER_SQRT_H  # the quiet block's


def figures(n_f: float, n_g: float, seconds: float, seed: int):
    rng = np.random.default_rng(seed)
    n = round(seconds / DT)
    dv = rng.standard_normal((n, 3)) * n_f * math.sqrt(DT)
    dth = rng.standard_normal((n, 3)) * n_g * math.sqrt(DT)
    return dv, dth, noise_figures(allan_deviation(dv, DT)), noise_figures(allan_deviation(dth, DT))


def test_the_shipped_spec() -> None:
    """The profile's [noise] is the SINS-R1 class block's: 0.03 °/√h and 75 µg/√Hz at 95 %."""
    spec = load_profile().noise
    assert spec.gyro_arw_max == pytest.approx(0.03 * DEG_PER_SQRT_H)
    assert spec.accel_vrw_max == pytest.approx(75.0 * UG_PER_SQRT_HZ)
    assert spec.confidence == 0.95 and spec.consistency_alpha == 0.001


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("gyro_arw_max_deg_per_sqrt_h", "-0.1"),
        ("accel_vrw_max_ug_per_sqrt_hz", '"lots"'),
        ("confidence", "1.5"),
        ("gyro_arw_max", "0.03"),  # no unit in the name: an unknown key
    ],
)
def test_a_bad_noise_key_is_refused_by_name(tmp_path: Path, key: str, value: str) -> None:
    prof = load_profile()
    (tmp_path / Path(prof.eds).name).write_bytes(Path(prof.eds).read_bytes())
    lines = [ln for ln in prof.path.read_text().splitlines() if ln.split("=")[0].strip() != key]
    at = lines.index(next(ln for ln in lines if ln.startswith("[noise]")))
    lines.insert(at + 1, f"{key} = {value}")
    bad = tmp_path / "bad.toml"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigError, match=f"noise.{key}"):
        load_profile(bad)


def test_gate_rules_pass_fail_and_unsure() -> None:
    """The quiet block passes; three times the ARW spec fails naming the figure and the spec; a
    figure barely above spec on 3 s of data is a warning, not a NO-GO."""
    _, _, f_fig, g_fig = figures(N_F, N_G, 30.0, 1)
    rows = noise_rows(f_fig, g_fig, SPEC)
    assert [r.status for r in rows] == ["pass"] * 6
    assert noise_gate(rows, SPEC) == ([], [])
    _, _, f_fig, g_fig = figures(N_F, 3 * SPEC.gyro_arw_max, 30.0, 2)
    reasons, _ = noise_gate(noise_rows(f_fig, g_fig, SPEC), SPEC)
    assert len(reasons) == 3 and all("ARW" in r and "specification of 0.0300 °/√h" in r for r in reasons), reasons
    _, _, f_fig, g_fig = figures(N_F, 1.02 * SPEC.gyro_arw_max, 3.0, 3)
    rows = noise_rows(f_fig, g_fig, SPEC)
    reasons, _warnings = noise_gate(rows, SPEC)
    assert not reasons and {r.status for r in rows[3:]} == {"unsure"}


def test_an_unmodelled_curve_is_unmeasured_not_a_no_go() -> None:
    """A strong sinusoid (sway) on white noise: the noise model does not fit it, the row reads
    'unmeasured' and the gate warns instead of a NO-GO."""
    rng = np.random.default_rng(4)
    n = round(60.0 / DT)
    t = np.arange(n) * DT
    sway = 2e-3 * np.sin(2 * np.pi * 0.45 * t)  # rad/s, about 2′ peak of attitude
    dth = rng.standard_normal((n, 3)) * N_G * math.sqrt(DT) + sway[:, None] * DT
    dv = rng.standard_normal((n, 3)) * N_F * math.sqrt(DT)
    rows = noise_rows(noise_figures(allan_deviation(dv, DT)), noise_figures(allan_deviation(dth, DT)), SPEC)
    assert [r.status for r in rows[3:]] == ["unmeasured"] * 3
    reasons, warnings = noise_gate(rows, SPEC)
    assert not reasons and len(warnings) == 3 and "not gated" in warnings[0]


def test_stage_consistency_flags_a_bias_that_moved() -> None:
    """Three 10 s stages of the quiet block's white noise: no flag (for 10 seeds, at α = 0.001);
    the same with the gyro X bias stepping by 10 × its stage σ in stage 3: flagged, naming g_b X."""
    n = round(10.0 / DT)
    flags = []
    for seed in range(10):
        dv, dth, f_fig, g_fig = figures(N_F, N_G, 30.0, 100 + seed)
        f_means = dv.reshape(3, n, 3).sum(axis=1) / 10.0
        g_means = dth.reshape(3, n, 3).sum(axis=1) / 10.0
        c = stage_consistency(f_means, g_means, 10.0, f_fig, g_fig, SPEC.consistency_alpha)
        assert c is not None and c.dof == 2
        flags.append(c.flagged)
        if seed == 0:
            g_means[2, 0] += 10 * N_G / math.sqrt(10.0)
            moved = stage_consistency(f_means, g_means, 10.0, f_fig, g_fig, SPEC.consistency_alpha)
            assert moved is not None and moved.flagged and moved.moved == ["g_b X"], moved
            assert "a bias moved" in moved.message()
    assert sum(flags) == 0


def test_the_live_sums_cost_does_not_depend_on_the_length() -> None:
    """The live accumulator keeps a bounded tail, whatever has been fed (memory stays flat)."""
    acc = AllanAccumulator(DT, max_tau_s=10.0)
    rng = np.random.default_rng(5)
    for _ in range(30):
        acc.feed(rng.standard_normal((400, 3)) * 1e-6)
    tail = acc._tail.shape[0]
    for _ in range(30):
        acc.feed(rng.standard_normal((400, 3)) * 1e-6)
    assert acc._tail.shape[0] == tail <= 2 * 10.0 / DT + 1


def noisy(arw_deg_sqrt_h: float):
    sc = load_scenario("quiet").spec
    return replace(sc, noise=replace(sc.noise, gyro_arw=arw_deg_sqrt_h * DEG_PER_SQRT_H))


@pytest.mark.slow
def test_three_times_the_arw_spec_is_no_go_before_the_countdown_ends(tmp_path: Path) -> None:
    """A block with 3 × the profile's ARW spec (0.09 °/√h), over CANopen: the gate is certain at
    the end of the alignment, the countdown ends early as a NO-GO naming ARW and the spec, the
    block is left applying nothing. (On main this block is written.)"""
    result, s, held, events = session_run("can-virtual", tmp_path, spec=noisy(0.09))
    assert result["status"] == "no-go" and "ended early" in result["message"], result["message"]
    assert re.search(r"ARW X is 0\.0[89]\d\d °/√h \(at least 0\.0\d+ at 95 % confidence\)", result["message"])
    assert "specification of 0.0300 °/√h" in result["message"]
    assert held == (ZERO, 0) and result["written"] is None
    assert "stage 3" not in phases(events)  # the countdown did not run to its end
    full = (SHORT.settle_seconds + SHORT.align_seconds + SHORT.stages * SHORT.stage_seconds) / DT
    assert s.stream.index < full - SHORT.stage_seconds / DT
    noise = result["noise"]
    assert [r["status"] for r in noise["table"]] == ["pass"] * 3 + ["fail"] * 3
    assert all(abs(r["value"] - 0.09) < 4 * r["sigma"] for r in noise["table"][3:])  # the truth, within 4σ


def test_the_noisy_block_scenario_over_uart(tmp_path: Path) -> None:
    """The shipped `noisy-block` scenario (3 × quiet: 150 µg/√Hz, 0.06 °/√h; 2 × the spec) over a
    pseudo-terminal: NO-GO before the countdown ends, every VRW and ARW named."""
    result, _s, held, events = session_run("uart-pty", tmp_path, spec=load_scenario("noisy-block").spec)
    assert result["status"] == "no-go" and "ended early" in result["message"], result["message"]
    for name in ("VRW X", "VRW Y", "VRW Z", "ARW X", "ARW Y", "ARW Z"):
        assert name in result["message"]
    assert held == (ZERO, 0) and "stage 3" not in phases(events)


# --- sinsbench allan RECORD|SCENARIO ------------------------------------------------------------


@pytest.mark.slow
def test_allan_command_on_a_record_gives_the_sessions_own_figures(tmp_path: Path, capsys) -> None:
    """A quiet session over CANopen is written with its noise table all pass and no moved bias;
    `sinsbench allan RECORD` decodes its capture and prints the same figures (the same data: the
    last alignment and its stages), exit 0."""
    import json

    from sinsbench.cli import main
    from sinsbench.errors import EXIT_OK

    result, _s, _held, _events = session_run("can-virtual", tmp_path)
    assert result["status"] == "written", result["message"]
    noise = result["noise"]
    assert [r["status"] for r in noise["table"]] == ["pass"] * 6
    assert noise["no_go"] == [] and noise["consistency"] is not None and not noise["consistency"]["flagged"]
    capsys.readouterr()
    assert main(["allan", str(tmp_path / "rec-can-virtual"), "--json"]) == EXIT_OK
    doc = json.loads(capsys.readouterr().out)
    for key in ("accelerometers", "gyros"):
        np.testing.assert_allclose(doc[key]["n"], noise[key]["n"], rtol=1e-9)
    assert [r["status"] for r in doc["table"]] == ["pass"] * 6
    assert doc["data"].startswith("the last alignment and 3 stage(s)")


def test_allan_command_on_scenarios_and_its_exit_codes(tmp_path: Path, capsys) -> None:
    """`sinsbench allan SCENARIO`: quiet passes (exit 0), noisy-block fails every figure (exit 5,
    naming the spec); a missing record folder or an unknown scenario is exit 3, a bad --seconds 2.
    --out draws the plot with matplotlib, and says how to get it without."""
    import json

    from sinsbench.cli import main
    from sinsbench.errors import EXIT_CONFIG, EXIT_NOGO, EXIT_OK, EXIT_USAGE

    assert main(["allan", "quiet", "--seconds", "30"]) == EXIT_OK
    out = capsys.readouterr().out
    assert "ARW X °/√h" in out and "pass" in out and "fail" not in out
    assert "µg/√h" in out and "°/h/√h" in out  # K in the profile's units of a random walk
    png = tmp_path / "allan.png"
    assert main(["allan", "noisy-block", "--seconds", "30", "--json", "--out", str(png)]) == EXIT_NOGO
    doc = json.loads(capsys.readouterr().out)
    assert [r["status"] for r in doc["table"]] == ["fail"] * 6
    assert all("specification of" in r for r in doc["no_go"])
    try:
        import matplotlib  # noqa: F401

        assert png.stat().st_size > 1000 and doc["plot"] == str(png)
    except ModuleNotFoundError:
        assert doc["plot"] is None and "pip install 'sinsbench[plots]'" in doc["plot_note"]
    assert main(["allan", str(tmp_path / "no-such-record") + "/"]) == EXIT_CONFIG
    assert main(["allan", "no-such-scenario"]) == EXIT_CONFIG
    assert main(["allan", "quiet", "--seconds", "0"]) == EXIT_USAGE


def test_the_spec_line_is_drawn_only_where_white_noise_rules() -> None:
    """The wander block's accelerometers pass their N spec, yet their curve rises over N_max/√τ at
    the longest τ (its bias instability): the plot's spec line stops before them, and within it the
    curve stays under the line; the gyros' white noise rules every τ of 300 s."""
    from sinsbench.commands.allan import _scenario_increments, white_noise_span

    spec = load_profile().noise
    dv, dth, dt, _what = _scenario_increments("wander", None, 300.0)
    for x, limit, whole in ((dv, spec.accel_vrw_max, False), (dth, spec.gyro_arw_max, True)):
        ad = allan_deviation(x, dt)
        fig = noise_figures(ad)
        assert np.all(fig.n < limit)  # the table says pass
        span = white_noise_span(ad, fig)
        over = np.any(ad.adev > limit / np.sqrt(ad.tau)[:, None], axis=1)
        assert span[0] and not np.any(over & span)
        assert bool(np.all(span)) is whole and bool(np.any(over)) is not whole
        first_out = int(np.argmin(span)) if not whole else span.size
        assert np.all(span[:first_out]) and not np.any(span[first_out:])  # one span from the shortest τ


def test_the_live_view_shows_the_noise_against_spec() -> None:
    """The console's noise line: each triad's figures, the spec and the worst status."""
    from rich.console import Console

    from sinsbench.console import render
    from sinsbench.session.view import LiveView

    _, _, f_fig, g_fig = figures(N_F, 3 * SPEC.gyro_arw_max, 10.0, 6)
    v = LiveView()
    v.noise = noise_rows(f_fig, g_fig, SPEC)
    line = v.noise_text()
    assert line.startswith("VRW 49.9 49.3 49.6 µg/√Hz (spec ≤ 75.0 µg/√Hz) pass")
    assert "°/√h (spec ≤ 0.0300 °/√h) fail" in line and " · ARW 0.09" in line
    con = Console(record=True, width=160)
    con.print(render(v))
    text = con.export_text()
    assert "noise   VRW 49.9" in text and "(spec ≤ 0.0300 °/√h) fail" in text


@pytest.mark.slow
def test_a_bias_that_moves_between_stages_is_a_warning_in_the_review_and_result(tmp_path: Path) -> None:
    """A block warming up fast (τ 60 s, 50 µg/°C on X): its accelerometer X bias moves by far more
    than its noise between the 12 s stages. The profile's warm-up wait is opened wide (100 °C/min)
    so the countdown runs while the block warms (the shipped profile waits for the warm-up first,
    and then nothing moves). Over CANopen the session is still written (a warning, not a NO-GO),
    the review event and the result's noise say the bias moved, naming f_b X."""
    from sinsbench.core.units import UG

    sc = load_scenario("warm-up").spec
    assert sc.thermal is not None
    thermal = replace(sc.thermal, tau_s=60.0, accel_bias_tc=np.array([50.0, 0.0, 0.0]) * UG)
    base = load_profile()
    no_wait = replace(base, temperature=replace(base.temperature, max_rate=100.0 / 60.0))
    result, _s, _held, events = session_run(
        "can-virtual", tmp_path, profile=no_wait, spec=replace(sc, thermal=thermal)
    )
    assert result["status"] == "written", result["message"]
    c = result["noise"]["consistency"]
    assert c["flagged"] and "f_b X" in c["moved"] and c["p_value"] < 1e-6
    review = next(e for e in events if e["event"] == "review")
    assert any("a bias moved between the countdown stages" in w and "f_b X" in w for w in review["warnings"])
