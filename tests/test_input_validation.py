"""Every option and file value is checked before a link is opened (a missing height, a stage that
is not a whole number of marks among them).

The link in these commands is a loopback port nobody listens on (or a CAN interface that does
not exist): a value that got past the checks would reach the link and exit 4, so exit 2 (an
option) or 3 (a file) with the option or file named proves it was refused before any link was
opened. No call may raise: ``main`` returns an exit code for every input, never a traceback.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from sinsbench.cli import _parser, main
from sinsbench.commands.common import site_from_args
from sinsbench.core.units import DEG, DEG_PER_H, MG, UG
from sinsbench.errors import EXIT_CONFIG, EXIT_LINK, EXIT_USAGE
from sinsbench.files.device_profile import REVIEW_FLOORS, ReviewLimits, load_profile
from sinsbench.files.resources import profiles_dir
from sinsbench.files.tomlcheck import ConfigError
from sinsbench.session.runner import SessionConfig

NOBODY = ["--link", "uart", "--port", "socket://127.0.0.1:1"]  # refused at once: nothing listens on port 1
SITE = ["--lat", "35.69", "--alt", "1190"]
SHIPPED = (profiles_dir() / "sins-r1.toml").read_text(encoding="utf-8")


def _profile(tmp_path: Path, text: str, name: str = "p.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    (tmp_path / "sins-r1.eds").write_bytes((profiles_dir() / "sins-r1.eds").read_bytes())
    return p


def _with_review(key: str, value: str, text: str = SHIPPED) -> str:
    """``text`` (the shipped profile) with one ``[review]`` key set to ``value``."""
    out, n = re.subn(rf"(?m)^{key} = [^#\n]*", f"{key} = {value} ", text)
    assert n == 1, key
    return out


# --- finding 5: the review has floors no profile can loosen ------------------------------------
def test_a_profile_without_review_takes_the_shipped_limits(tmp_path: Path) -> None:
    text = SHIPPED[: SHIPPED.index("[review]")]
    prof = load_profile(_profile(tmp_path, text))
    assert prof.review == load_profile().review == ReviewLimits()
    r = prof.review
    assert r.f_limit == pytest.approx(1.0 * MG) and r.g_limit == pytest.approx(10 * DEG_PER_H)
    assert r.f_sigma_max == pytest.approx(30 * UG) and r.g_sigma_max == pytest.approx(1 * DEG_PER_H)
    assert r.max_lost_samples == 0 and r.motion_accel == pytest.approx(2 * MG)


def test_an_empty_review_section_takes_the_shipped_limits(tmp_path: Path) -> None:
    text = SHIPPED[: SHIPPED.index("[review]")] + "[review]\n"
    assert load_profile(_profile(tmp_path, text)).review == ReviewLimits()


@pytest.mark.parametrize(
    ("key", "value", "floor"),
    [
        ("max_lost_samples", "1000000000", "floor of 0"),
        ("max_lost_samples", "1", "floor of 0"),
        ("g_sigma_max_deg_h", "1e300", "floor of 3.33333 °/h"),  # g_limit 10 °/h / 3
        ("f_sigma_max_ug", "400", "floor of 333.333 µg"),  # f_limit 1 mg / 3
        ("motion_accel_mg", "1e300", "floor of 5.09858 mg"),  # the ICD's 0.05 m/s²
        ("motion_rate_deg_s", "0.01", "floor of 0.00572958 °/s"),  # the ICD's 1e-4 rad/s
        ("motion_scatter_m_s2", "1000.0", "floor of 0.5 m/s²"),
        ("f_limit_mg", "5.2", "floor of 5.09858 mg"),
        ("g_limit_deg_h", "21", "floor of 20.6265 °/h"),
    ],
)
def test_a_looser_review_limit_is_refused_naming_file_key_and_floor(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], key: str, value: str, floor: str
) -> None:
    p = _profile(tmp_path, _with_review(key, value))
    with pytest.raises(ConfigError) as exc:
        load_profile(p)
    msg = str(exc.value)
    assert str(p) in msg and f"'review.{key}'" in msg and floor in msg and "never loosen" in msg, msg
    # through the command: exit 3 (a file), before the link is tried
    assert main(["countdown", *NOBODY, *SITE, "--profile", str(p)]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert f"review.{key}" in err and "Traceback" not in err


def test_the_sigma_floor_follows_the_profiles_own_limit(tmp_path: Path) -> None:
    """A tighter f_limit tightens the σ floor with it: 0.3 mg / 3 = 100 µg."""
    text = _with_review("f_limit_mg", "0.3")
    review = load_profile(_profile(tmp_path, _with_review("f_sigma_max_ug", "100", text))).review
    assert review.f_sigma_max == pytest.approx(100 * UG)
    with pytest.raises(ConfigError, match=r"floor of 100 µg"):
        load_profile(_profile(tmp_path, _with_review("f_sigma_max_ug", "101", text), "q.toml"))


def test_tighter_limits_and_limits_at_their_floor_are_accepted(tmp_path: Path) -> None:
    text = SHIPPED
    for key, value in (
        ("f_limit_mg", repr(REVIEW_FLOORS["f_limit"][0] / MG)),  # exactly the ICD's range
        ("g_limit_deg_h", "5.0"),
        ("f_sigma_max_ug", "10"),
        ("motion_accel_mg", "1.0"),
        ("motion_rate_deg_s", repr(REVIEW_FLOORS["motion_rate"][0] / DEG)),
    ):
        text = _with_review(key, value, text)
    r = load_profile(_profile(tmp_path, text)).review
    assert r.f_limit == pytest.approx(0.05) and r.g_limit == pytest.approx(5 * DEG_PER_H)
    assert r.f_sigma_max == pytest.approx(10 * UG) and r.motion_rate == pytest.approx(1e-4)


# --- finding 7: options checked before they are used -----------------------------------------
@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["--lat", "10", "--alt", "nan"], "--alt"),
        (["--lat", "10", "--alt", "inf"], "--alt"),
        (["--lat", "10", "--alt", "1e300"], "--alt"),
        (["--lat", "10", "--alt", "-600"], "--alt"),
        (["--lat", "nan", "--alt", "0"], "--lat"),
        (["--lat", "91", "--alt", "0"], "--lat"),
        ([*SITE, "--azimuth", "nan"], "--azimuth"),
        ([*SITE, "--azimuth", "inf"], "--azimuth"),
        ([*SITE, "--azimuth", "1e300"], "--azimuth"),
        ([*SITE, "--gravity", "nan"], "--gravity"),
        ([*SITE, "--gravity", "12"], "--gravity"),
        ([*SITE, "--azimuth-axis", "W"], "--azimuth-axis"),
        ([*SITE, "--align-seconds", "nan"], "--align-seconds"),
        ([*SITE, "--align-seconds", "1e9"], "--align-seconds"),
        ([*SITE, "--align-seconds", "0"], "--align-seconds"),
        ([*SITE, "--stage-seconds", "1e9"], "--stage-seconds"),
        ([*SITE, "--stage-seconds", "0"], "--stage-seconds"),
        ([*SITE, "--stage-seconds", "-60"], "--stage-seconds"),
        ([*SITE, "--stage-seconds", "inf"], "--stage-seconds"),
        ([*SITE, "--stages", "100000"], "--stages"),
        ([*SITE, "--stages", "0"], "--stages"),
        ([*SITE, "--mark-seconds", "0"], "--mark-seconds"),
        ([*SITE, "--mark-seconds", "nan"], "--mark-seconds"),
        ([*SITE, "--settle-seconds", "-1"], "--settle-seconds"),
        ([*SITE, "--settle-seconds", "1e9"], "--settle-seconds"),
        ([*SITE, "--baudrate", "0"], "--baudrate"),
        ([*SITE, "--baudrate", "-9600"], "--baudrate"),
    ],
)
def test_a_bad_option_is_refused_before_the_link_is_opened(
    capsys: pytest.CaptureFixture[str], args: list[str], option: str
) -> None:
    assert main(["countdown", *NOBODY, *args]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert option in err and "Traceback" not in err and "cannot open" not in err, err


@pytest.mark.parametrize("node", ["0", "200", "-1", "128", "0x80", "x"])
def test_a_node_id_outside_1_127_is_refused(capsys: pytest.CaptureFixture[str], node: str) -> None:
    link = ["--link", "canopen", "--interface", "nosuchbus", "--channel", "x", f"--node-id={node}"]
    assert main(["countdown", *link, *SITE]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "--node-id" in err and "cannot open" not in err, err


@pytest.mark.parametrize("bitrate", ["0", "-1", "5000000"])
def test_a_can_bitrate_out_of_range_is_refused(capsys: pytest.CaptureFixture[str], bitrate: str) -> None:
    link = ["--link", "canopen", "--interface", "nosuchbus", "--channel", "x", "--bitrate", bitrate]
    assert main(["countdown", *link, *SITE]) == EXIT_USAGE
    assert "--bitrate" in capsys.readouterr().err


def test_good_options_reach_the_link(capsys: pytest.CaptureFixture[str]) -> None:
    """The checks do not refuse what is right: these get as far as the (absent) link."""
    for extra in (
        ["--node-id", "1"],
        ["--node-id", "127"],
        ["--node-id", "0x20", "--bitrate", "500000"],
    ):
        link = ["--link", "canopen", "--interface", "nosuchbus", "--channel", "x", *extra]
        assert main(["countdown", *link, *SITE]) == EXIT_LINK, extra
    assert main(["countdown", *NOBODY, "--lat", "10", "--gravity", "9.79", "--azimuth", "-90"]) == EXIT_LINK
    assert main(["countdown", *NOBODY, *SITE, "--stage-seconds", "12", "--mark-seconds", "1.2"]) == EXIT_LINK
    assert "cannot open" in capsys.readouterr().err


def test_stage_seconds_zero_is_refused_before_the_link_is_opened(capsys: pytest.CaptureFixture[str]) -> None:
    """On main ``--stage-seconds 0`` met the link first (exit 4 here, where nothing listens)."""
    assert main(["countdown", *NOBODY, *SITE, "--stage-seconds", "0"]) == EXIT_USAGE
    assert "--stage-seconds 0" in capsys.readouterr().err


# --- nothing about the site is assumed ---------------------------------------------------------
def test_lat_without_height_or_gravity_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["countdown", *NOBODY, "--lat", "35.69"]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "--alt" in err and "--gravity" in err and "0 m" in err and "cannot open" not in err
    assert main(["countdown", *NOBODY, "--lat", "35.69", "--azimuth", "47"]) == EXIT_USAGE


def test_the_site_options_make_the_site_they_say() -> None:
    p = _parser("countdown")
    args = p.parse_args(["countdown", *NOBODY, "--lat", "35.69", "--alt", "1190", "--azimuth", "-90"])
    site = site_from_args(args)
    assert site.height_m == 1190.0 and site.azimuth_rad == pytest.approx(270 * DEG)  # wrapped to [0, 360)
    args = p.parse_args(["countdown", *NOBODY, "--lat", "35.69", "--gravity", "9.7963", "--azimuth", "360"])
    site = site_from_args(args)
    assert site.g == 9.7963 and site.azimuth_rad == 0.0


# --- a stage is a whole number of marks --------------------------------------------------------
def test_a_stage_that_is_not_whole_marks_is_refused_with_the_nearest_valid_values(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["countdown", *NOBODY, *SITE, "--stage-seconds", "20"]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "--stage-seconds 20" in err and "18 or 24" in err and "--mark-seconds 6.66667 or 5" in err
    with pytest.raises(ValueError, match="18 or 24"):
        SessionConfig(stage_seconds=20)
    # what divides is accepted, however the decimal rounds (12 / 1.2 = 10.000000000000002)
    assert SessionConfig(stage_seconds=12, mark_seconds=1.2).stage_seconds == 12
    assert SessionConfig(stage_seconds=0.3, mark_seconds=0.1).mark_seconds == 0.1


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"align_seconds": float("nan")}, "--align-seconds"),
        ({"align_seconds": 3601}, "--align-seconds"),
        ({"stages": 11}, "--stages"),
        ({"stages": 2.5}, "--stages"),
        ({"stage_seconds": 3606, "mark_seconds": 6}, "--stage-seconds"),
        ({"stage_seconds": 9}, "at least two marks"),
        ({"stage_seconds": 60, "mark_seconds": 0.005}, "--mark-seconds"),
        ({"stage_seconds": 3600, "mark_seconds": 0.01}, "at most 1000"),
        ({"settle_seconds": float("inf")}, "--settle-seconds"),
        ({"stamp": -1}, "stamp"),
        ({"stamp": 2**32}, "stamp"),
    ],
)
def test_the_session_config_refuses_an_unbounded_countdown(kw: dict, message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        SessionConfig(**kw)


def test_the_demo_checks_its_options_before_starting_the_block(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--yes", "--json", "--stage-seconds", "20"]) == EXIT_USAGE
    assert main(["demo", "--yes", "--json", "--stages", "100000"]) == EXIT_USAGE
    out = capsys.readouterr()
    assert '"event"' not in out.out and "18 or 24" in out.err


def test_the_demo_names_a_profile_it_cannot_load(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--yes", "--json", "--profile", str(tmp_path / "no.toml")]) == EXIT_CONFIG
    out = capsys.readouterr()
    assert '"event"' not in out.out and "no.toml" in out.err and "Traceback" not in out.err


# --- finding 7: files that are not what they should be -----------------------------------------
def _nested(tmp_path: Path) -> Path:
    p = tmp_path / "nested.toml"
    p.write_text("a = " + "[" * 50_000 + "]" * 50_000 + "\n", encoding="utf-8")
    return p


def _binary(tmp_path: Path, name: str) -> Path:
    p = tmp_path / name
    p.write_bytes(bytes(range(256)) * 16)
    return p


@pytest.mark.parametrize("option", ["--profile", "--site"])
def test_a_deeply_nested_toml_is_refused_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str
) -> None:
    p = _nested(tmp_path)
    site = [] if option == "--site" else SITE
    assert main(["countdown", *NOBODY, *site, option, str(p)]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert str(p) in err and "nested too deeply" in err and "Traceback" not in err


@pytest.mark.parametrize("sep", [".", " . "])
def test_a_key_of_thousands_of_dotted_parts_is_refused_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], sep: str
) -> None:
    """tomllib's time grows with the square of a key's parts (100 000 take hours): refused first."""
    p = _profile(tmp_path, SHIPPED.replace('name = "SINS-R1"', "name" + f"{sep}a" * 3000 + " = 1"))
    assert main(["countdown", *NOBODY, *SITE, "--profile", str(p)]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert str(p) in err and "dotted parts" in err and "line 4" in err
    ok = SHIPPED.replace("rates_hz = [100, 200, 400, 1000]", "rates_hz = [" + "1.5, " * 200 + "100, 200]")
    with pytest.raises(ConfigError, match="positive integers"):  # many floats on a line are not a deep key
        load_profile(_profile(tmp_path, ok, "floats.toml"))


def test_a_deeply_nested_scenario_is_refused_naming_the_file(tmp_path: Path, capsys) -> None:
    p = _nested(tmp_path)
    assert main(["demo", "--yes", "--scenario", str(p)]) == EXIT_CONFIG
    assert main(["offline", str(p)]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert str(p) in err and "nested too deeply" in err


@pytest.mark.parametrize("option", ["--profile", "--site"])
def test_a_binary_file_is_refused_naming_it_and_what_was_expected(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str
) -> None:
    p = _binary(tmp_path, "blob.toml")
    site = [] if option == "--site" else SITE
    assert main(["countdown", *NOBODY, *site, option, str(p)]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert str(p) in err and "not a TOML file" in err and "UTF-8" in err


def test_a_folder_given_as_a_profile_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "dir.toml"
    folder.mkdir()
    assert main(["countdown", *NOBODY, *SITE, "--profile", str(folder)]) == EXIT_CONFIG
    assert "is a folder" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("eds", "expect"),
    [
        ("/etc/passwd", "not an EDS"),
        ("blob.eds", "not an EDS (expected a CANopen EDS, INI text"),
        ("empty.eds", "not an EDS (expected a CANopen EDS): it has no [FileInfo]"),
        ("bare.eds", "lacks object(s) 0x1008"),
        (".", "is a folder"),
    ],
)
def test_an_eds_that_is_not_an_eds_is_refused_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], eds: str, expect: str
) -> None:
    _binary(tmp_path, "blob.eds")
    (tmp_path / "empty.eds").write_text("[Something]\nKey=1\n", encoding="utf-8")
    (tmp_path / "bare.eds").write_text(
        "[FileInfo]\nFileName=bare.eds\n[DeviceInfo]\nVendorName=x\n[MandatoryObjects]\nSupportedObjects=0\n",
        encoding="utf-8",
    )
    p = _profile(tmp_path, SHIPPED.replace('eds = "sins-r1.eds"', f'eds = "{eds}"'))
    for link in (NOBODY, ["--link", "canopen", "--interface", "nosuchbus", "--channel", "x"]):
        assert main(["countdown", *link, *SITE, "--profile", str(p)]) == EXIT_CONFIG
        err = capsys.readouterr().err
        assert expect in err and "Cannot import from" not in err and "Traceback" not in err, err
        shown = "/etc/passwd" if eds.startswith("/") else str(tmp_path / eds) if eds != "." else str(tmp_path)
        assert shown in err, err


def test_a_site_file_without_height_or_gravity_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "site.toml"
    p.write_text("latitude_deg = 35.69\nazimuth_deg = 47.0\n", encoding="utf-8")
    assert main(["countdown", *NOBODY, "--site", str(p)]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert str(p) in err and "'height_m' is missing" in err and "cannot open" not in err
    p.write_text("latitude_deg = 35.69\ngravity_m_s2 = 9.7963\n", encoding="utf-8")
    assert main(["countdown", *NOBODY, "--site", str(p)]) == EXIT_LINK  # a surveyed gravity is enough


def test_offline_checks_the_countdown_shape_too(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["offline", "quiet", "--stage-seconds", "20"]) == EXIT_USAGE
    assert main(["offline", "quiet", "--stages", "100000"]) == EXIT_USAGE
    assert "18 or 24" in capsys.readouterr().err


def test_a_record_folder_that_holds_a_session_is_refused_before_the_link(tmp_path: Path, capsys) -> None:
    (tmp_path / "result.json").write_text("{}")
    assert main(["countdown", *NOBODY, *SITE, "--record", str(tmp_path)]) == EXIT_CONFIG
    assert "already holds a session record" in capsys.readouterr().err
    assert main(["countdown", *NOBODY, *SITE, "--record", str(tmp_path / "result.json")]) == EXIT_CONFIG
    assert "is a file" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["--speed", "nan"], "--speed"),
        (["--speed", "inf"], "--speed"),
        (["--speed", "-1"], "--speed"),
        (["--node-id", "0"], "--node-id"),
        (["--node-id", "200"], "--node-id"),
        (["--tcp", "70000"], "--tcp"),
        (["--seconds", "nan"], "--seconds"),
    ],
)
def test_sim_checks_its_options_before_serving(capsys: pytest.CaptureFixture[str], args: list, option: str) -> None:
    """``--seconds 0``: a value that got through would serve for no time and exit 0."""
    argv = ["sim", *args] if option == "--seconds" else ["sim", *args, "--seconds", "0"]
    assert main(argv) == EXIT_USAGE
    assert option in capsys.readouterr().err


@pytest.mark.parametrize("value", ["timing=1", "bitrate=fast"])
@pytest.mark.parametrize("command", ["status", "countdown"])
def test_bus_kwargs_that_are_no_bit_timing_are_a_usage_error(
    command: str, value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--bus-kwargs timing=1`` reached python-can's configuration as the number 1 and ended in an
    AttributeError; it is refused before any bus is opened, naming the option."""
    argv = [command, "--link", "canopen", "-i", "virtual", "-c", "walk", "--bus-kwargs", value]
    assert main([*argv, *SITE] if command == "countdown" else argv) == EXIT_USAGE
    assert "--bus-kwargs gives " + value.split("=")[0] in capsys.readouterr().err


def test_a_path_that_is_not_a_regular_file_is_refused_before_it_is_read(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A FIFO as --profile hung for ever (nothing writes to it); /dev/zero never ends; a path of
    400 characters was an OSError traceback. Each is a file error naming the option, exit 3."""
    import os

    fifo = tmp_path / "profile.toml"
    os.mkfifo(fifo)
    for path, why in [
        (str(fifo), "is a FIFO, not a regular file"),
        ("/dev/zero", "is a device, not a regular file"),
        (str(tmp_path / ("p" * 400)), "is 4"),
    ]:
        for argv in (["countdown", *NOBODY, *SITE, "--profile", path], ["history", "--profile", path]):
            assert main(argv) == EXIT_CONFIG, argv
            err = capsys.readouterr().err
            assert err.startswith("error: --profile ") and why in err, err
    assert main(["replay", str(fifo)]) == EXIT_CONFIG
    assert "is a FIFO, not a folder" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("rates", "why"),
    [("[7]", "[7] not among"), ("[100, 200, 7, 1000]", "[7] not among"), ("[200, 200]", "a rate given twice")],
)
def test_a_profile_s_rates_are_the_icd_s(tmp_path: Path, rates: str, why: str) -> None:
    text = SHIPPED.replace("rates_hz = [100, 200, 400, 1000]", f"rates_hz = {rates}").replace(
        "default_rate_hz = 200", "default_rate_hz = 200" if "200" in rates else "default_rate_hz = 7"
    )
    with pytest.raises(ConfigError) as exc:
        load_profile(_profile(tmp_path, text))
    assert "sampling.rates_hz" in str(exc.value) and why in str(exc.value)
    assert load_profile(_profile(tmp_path, SHIPPED.replace("[100, 200, 400, 1000]", "[200, 1000]"), "ok.toml"))


@pytest.mark.parametrize(
    "turn", ["turn_deg = [0, 0, 0]", "turn_deg = [0.0, -0.0, 0.0]", "azimuth_deg = 0", "elevation_deg = 0.0"]
)
def test_a_plan_turn_that_does_not_turn_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], turn: str
) -> None:
    from sinsbench.files.plan_file import load_plan

    p = tmp_path / "still.toml"
    p.write_text(f'name = "still"\n[[dwell]]\nstages = 1\n[[dwell]]\nstages = 1\n{turn}\n', encoding="utf-8")
    with pytest.raises(ConfigError, match="does not turn the block"):
        load_plan(p)
    assert main(["countdown", *NOBODY, *SITE, "--plan", str(p)]) == EXIT_CONFIG
    assert "does not turn the block" in capsys.readouterr().err


@pytest.mark.parametrize("target", [":memory:", "file:x?mode=ro", "file:x", "h?x=1", ""])
@pytest.mark.parametrize("command", ["history", "countdown"])
def test_a_history_that_is_no_sqlite_file_is_refused_and_makes_no_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], command: str, target: str
) -> None:
    """``--history :memory:`` and ``file:x?mode=ro`` made files of those names in the working folder."""
    monkeypatch.chdir(tmp_path)
    argv = (
        ["history", "--history", target] if command == "history" else ["countdown", *NOBODY, *SITE, "--history", target]
    )
    assert main(argv) == EXIT_USAGE
    assert capsys.readouterr().err.startswith("error: --history ")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("special", ["fifo", "/dev/zero"])
def test_a_file_named_inside_a_file_that_is_no_regular_file_is_refused_unread(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], special: str
) -> None:
    """A profile whose ``eds`` names a FIFO waited for ever for a writer; ``/dev/zero`` never ends."""
    import os

    if special == "fifo":
        os.mkfifo(tmp_path / "fifo.eds")
    eds = "fifo.eds" if special == "fifo" else special
    p = _profile(tmp_path, re.sub(r'(?m)^eds = "[^"]*"', f'eds = "{eds}"', SHIPPED))
    assert main(["countdown", *NOBODY, *SITE, "--profile", str(p)]) == EXIT_CONFIG
    assert "is not a regular file" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("value", "code", "named"),
    [
        ("bitrate=-5", EXIT_USAGE, "--bus-kwargs gives -5 bit/s"),
        ("interface=udp_multicast", EXIT_USAGE, "--bus-kwargs names 'udp_multicast'"),
        ("interface=no-such-bus", EXIT_LINK, "--bus-kwargs: cannot open CAN interface 'no-such-bus'"),
    ],
)
def test_bus_kwargs_are_named_in_their_error(
    value: str, code: int, named: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """An interface or bit rate given in --bus-kwargs was reported as --interface's or the
    configuration's (the unknown interface even by the --interface name it overrode)."""
    assert main(["status", "--link", "canopen", "-i", "virtual", "-c", "walk", "--bus-kwargs", value]) == code
    assert named in capsys.readouterr().err
