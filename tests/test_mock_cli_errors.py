"""Usage errors of ``python -m sitl_mock``: refused at start-up, before anything runs, with one line naming the
option and what was given (``sitl_mock: error: --OPTION VALUE: ...``) and exit status 2."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from funnelpilot.config import load_config
from funnelpilot.expressions import MAX_LENGTH
from funnelpilot.scenario import disturbance
from sitl_mock.settings import ARDUPILOT, PX4, settings_from_config
from sitl_mock.vehicle import MockVehicle, default_params

ROOT = Path(__file__).resolve().parents[1]
#: A host name that never resolves (RFC 6761 reserves .invalid).
NO_HOST = "nohost.invalid"

#: the ArduPilot flavour's declared parameters
AP_DECLARED = default_params(settings_from_config(load_config(None), ARDUPILOT)).specs


def run_mock(*args: str, flavor: str = ARDUPILOT) -> subprocess.CompletedProcess:
    """``python -m sitl_mock`` on any free loopback port, no target, 0.2 s of sim time, fast, unless ``args`` say."""
    argv = [sys.executable, "-m", "sitl_mock", "--flavor", flavor, "--bind", "127.0.0.1:0", "--target", "none"]
    argv += ["--duration", "0.2", "--speed", "8", *args]  # later options win
    return subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=20)


def assert_refused(done: subprocess.CompletedProcess, message: str) -> None:
    """Exit 2, nothing on stdout (it never listened), and exactly ``sitl_mock: error: MESSAGE`` on stderr."""
    assert done.returncode == 2, (done.returncode, done.stdout, done.stderr)
    assert done.stdout == ""
    assert done.stderr == f"sitl_mock: error: {message}\n"


# --------------------------------------------------------------------------------------------- output files


@pytest.mark.parametrize("option", ["--latency-log", "--log"])
def test_an_output_file_in_a_missing_directory_is_refused_at_start_up(tmp_path, option):
    path = tmp_path / "nodir" / "out.csv"
    done = run_mock(option, str(path), "--duration", "30")  # refused at once: the run is never flown
    assert_refused(done, f"{option} {path}: cannot create the file (No such file or directory)")
    assert not path.parent.exists()


def test_the_latency_log_is_created_at_start_up_and_written_at_the_end(tmp_path):
    path = tmp_path / "latency.csv"
    argv = [sys.executable, "-m", "sitl_mock", "--flavor", PX4, "--bind", "127.0.0.1:0", "--target", "none"]
    proc = subprocess.Popen(
        [*argv, "--latency-log", str(path)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert "listening on" in proc.stdout.readline()
        assert path.exists()  # before any step was flown
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "stopped (SIGTERM)" in out
    assert path.read_text() == "time_boot_ms,latency_us,mock_us\n"  # no client: the header alone


# ------------------------------------------------------------------------------------------------ addresses


def test_a_port_in_use_is_refused_naming_it_and_truncates_no_log(tmp_path):
    log = tmp_path / "flown.csv"
    log.write_text("an earlier run\n")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        address = f"127.0.0.1:{taken.getsockname()[1]}"
        done = run_mock("--bind", address, "--log", str(log), "--latency-log", str(tmp_path / "latency.csv"))
    assert_refused(done, f"--bind {address}: address already in use")
    assert log.read_text() == "an earlier run\n" and not (tmp_path / "latency.csv").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--bind", f"{NO_HOST}:1"), f"--bind {NO_HOST}:1: cannot resolve host {NO_HOST!r}"),
        (("--target", f"{NO_HOST}:14757"), f"--target {NO_HOST}:14757: cannot resolve host {NO_HOST!r}"),
        (("--bind", "192.0.2.1:14758"), "--bind 192.0.2.1:14758: not an address of this machine"),
        (("--bind", "localhost"), "--bind: expected HOST:PORT, got 'localhost'"),
        (("--target", "127.0.0.1:port"), "--target: expected HOST:PORT, got '127.0.0.1:port'"),
        (("--bind", "127.0.0.1:65536"), "--bind: expected HOST:PORT, got '127.0.0.1:65536'"),
    ],
    ids=["bind-unresolvable", "target-unresolvable", "bind-not-local", "bind-no-port", "target-bad-port", "big-port"],
)
def test_an_unusable_address_is_refused_naming_the_option(args, message):
    assert_refused(run_mock(*args), message)


# ----------------------------------------------------------------------------------------------- parameters


@pytest.mark.parametrize(
    ("item", "message"),
    [
        ("GUID_OPTIONS=abc", "--param GUID_OPTIONS=abc: 'abc' is not a number"),
        ("GUID_TIMEOUT=", "--param GUID_TIMEOUT=: '' is not a number"),
        ("GUID_OPTIONS", "--param expects NAME=VALUE, got 'GUID_OPTIONS'"),
        (" =3", "--param expects NAME=VALUE, got ' =3'"),
        (
            "COM_OF_LOSS_T=1",
            "--param COM_OF_LOSS_T=1: unknown ardupilot parameter 'COM_OF_LOSS_T' (the mock knows "
            f"{len(AP_DECLARED)}: docs/mock.md lists them)",
        ),
        ("GUID_TIMEOUT=nan", "--param GUID_TIMEOUT=nan: must be a finite number"),
        ("ATC_RATE_R_MAX=1e400", "--param ATC_RATE_R_MAX=1e400: must be a finite number"),
        ("ATC_RATE_R_MAX=1081", "--param ATC_RATE_R_MAX=1081: must be in 0..1080"),
        ("MOT_THST_HOVER=0.1", "--param MOT_THST_HOVER=0.1: must be in 0.2..0.8"),
        ("GUID_OPTIONS=8.5", "--param GUID_OPTIONS=8.5: must be an integer"),
    ],
    ids=["not-a-number", "empty", "no-equals", "no-name", "unknown", "nan", "inf", "above", "below", "fraction"],
)
def test_a_bad_param_is_refused_naming_the_item(item, message):
    assert_refused(run_mock("--param", item), message)


def test_good_params_boot_and_names_may_be_lower_case():
    done = run_mock("--param", "guid_options=0", "--param", "GUID_TIMEOUT=0.5", "--param", "ATC_RATE_Y_MAX=1080")
    assert done.returncode == 0, done.stderr
    assert "stopped (duration)" in done.stdout


def test_boot_params_are_checked_in_process_too():
    """``MockVehicle`` refuses at boot what PARAM_SET would refuse at run time."""
    cfg = load_config(None)
    with pytest.raises(ValueError, match=r"parameter MC_ROLLRATE_MAX=inf: must be a finite number"):
        MockVehicle(settings_from_config(cfg, PX4, params={"MC_ROLLRATE_MAX": float("inf")}))
    with pytest.raises(ValueError, match=r"parameter COM_OF_LOSS_T=61: must be in 0\.\.60"):
        MockVehicle(settings_from_config(cfg, PX4, params={"COM_OF_LOSS_T": 61}))
    assert MockVehicle(settings_from_config(cfg, PX4, params={"COM_OF_LOSS_T": 60})).param("COM_OF_LOSS_T") == 60


@pytest.mark.parametrize(
    ("flavor", "item", "message"),
    [
        (PX4, "COM_OBL_RC_ACT=6", "--param COM_OBL_RC_ACT=6: must be in 0..5"),  # Terminate: not simulated
        (PX4, "COM_OBL_RC_ACT=1.5", "--param COM_OBL_RC_ACT=1.5: must be an integer"),
        (PX4, "MC_ROLLRATE_MAX=1801", "--param MC_ROLLRATE_MAX=1801: must be in 0..1800"),
        (ARDUPILOT, "ATC_RATE_Y_MAX=1800", "--param ATC_RATE_Y_MAX=1800: must be in 0..1080"),
    ],
    ids=["obl-terminate", "obl-fraction", "px4-rate-max", "ardupilot-rate-max"],
)
def test_boot_ranges_are_the_autopilots(flavor, item, message):
    """The boot ranges are the real ones: ArduPilot's ATC_RATE_*_MAX @Range 0 1080 (not PX4's 1800), PX4's
    COM_OBL_RC_ACT the simulated actions 0..5."""
    assert_refused(run_mock("--param", item, flavor=flavor), message)


def test_rate_limits_at_the_top_of_their_range_boot():
    for flavor, item in ((ARDUPILOT, "ATC_RATE_R_MAX=1080"), (PX4, "MC_YAWRATE_MAX=1800"), (PX4, "COM_OBL_RC_ACT=5")):
        done = run_mock("--param", item, flavor=flavor)
        assert done.returncode == 0 and "stopped (duration)" in done.stdout, (item, done.stderr)


# ------------------------------------------------------------------------------------ config expressions


def paper_config_with(tmp_path: Path, disturbance_deg_s2: list[str]) -> Path:
    """configs/paper.yaml (disturbance kind acceleration) with ``scenario.disturbance_deg_s2`` replaced."""
    cfg = yaml.safe_load((ROOT / "configs" / "paper.yaml").read_text())
    cfg["scenario"]["disturbance_deg_s2"] = disturbance_deg_s2
    path = tmp_path / "paper_deg_s2.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


@pytest.mark.parametrize(
    "text, problem",
    [
        ("2*sin(t", "invalid syntax"),  # refused by the config's validation
        ("1e308", "cannot convert"),  # valid, but 1e308 * pi overflows in the mock's conversion to rad/s^2
    ],
)
def test_a_bad_disturbance_deg_s2_is_refused_quoting_the_users_own_text(tmp_path, text, problem):
    """The mock converts scenario.disturbance_deg_s2 to rad/s^2 in the parsed expression's tree: one line names the
    key and quotes exactly the text given, never a rewrite of it such as "(1e308)*pi/180"."""
    done = run_mock("--config", str(paper_config_with(tmp_path, [text, "0", "0"])), flavor=PX4)
    assert done.returncode == 2 and done.stdout == "", (done.returncode, done.stdout, done.stderr)
    assert done.stderr.startswith("sitl_mock: error: ") and done.stderr.count("\n") == 1, done.stderr
    assert "scenario.disturbance_deg_s2[0]: " in done.stderr and problem in done.stderr, done.stderr
    assert f"'{text}'" in done.stderr and "pi/180" not in done.stderr, done.stderr


#: 496 characters: within MAX_LENGTH, but not once rewritten as "(text)*pi/180" (505).
LONG_TEXT = "+".join(["sin(t)"] * 71)


@pytest.mark.parametrize("text", ["2*sin(t)  # deg/s^2", LONG_TEXT], ids=["comment", "long"])
def test_the_mock_takes_a_disturbance_deg_s2_that_the_simulator_takes(tmp_path, text):
    """Texts the simulator flies that the mock refused while it parsed the rewrite "(text)*pi/180": a trailing
    comment (the rewrite's parenthesis never closes) and LONG_TEXT. The mock's d(t) [rad/s^2] is the simulator's
    to rounding (the mock scales in the tree, (x pi) / 180; the simulator the values, x (pi / 180))."""
    assert len(LONG_TEXT) <= MAX_LENGTH < len(f"({LONG_TEXT})*pi/180")
    cfg = load_config(paper_config_with(tmp_path, [text, "0", "0"]))
    mock, sim = settings_from_config(cfg, PX4).disturbance, disturbance(cfg)
    for t_s in (0.0, 0.37, 2.5, 19.9):
        assert mock[0](t_s) == pytest.approx(sim(t_s)[0], rel=1e-15, abs=1e-300)
        assert mock[1](t_s) == sim(t_s)[1] == 0.0
