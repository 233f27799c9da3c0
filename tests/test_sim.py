"""`hexpipe sim`: trace and figure of the nominal gait; gait switching; bad input."""

import subprocess
import sys

import pandas as pd
import pytest

from hexpipe.cli import main


def test_sim_writes_trace_and_path_figure(tmp_path):
    out = tmp_path / "sim"
    assert main(["sim", "--seconds", "4", "--start-offset", "0.5", "--switch-at", "2", "--out", str(out)]) == 0
    trace = pd.read_parquet(out / "trace.parquet")
    assert len(trace) == 160
    for col in ["time", "x", "y", "z", "roll", "pitch", "yaw", "cmd_LF_knee", "filt_LF_knee", "contact_RM"]:
        assert col in trace
    assert trace["y"].iloc[0] == pytest.approx(0.5, abs=0.005)  # first row: after one control step
    assert trace["x"].iloc[-1] > 0.3
    assert (out / "path.png").stat().st_size > 10_000 and (out / "path.svg").exists()
    # the switch to the wave gait changes the phase pattern: LF and LM no longer in antiphase
    late = trace[trace["time"] > 3.0]
    early = trace[(trace["time"] > 1.0) & (trace["time"] < 2.0)]
    anti_early = (early["hopf_x_LF"] * early["hopf_x_LM"] < 0).mean()
    anti_late = (late["hopf_x_LF"] * late["hopf_x_LM"] < 0).mean()
    assert anti_early > 0.85 and anti_late < 0.35  # wave: LM lags LF by 60°, opposite signs 1/6 of the time


def test_sim_bad_input_exits_nonzero_without_writing(tmp_path):
    out = tmp_path / "sim"
    r = subprocess.run(
        [sys.executable, "-m", "hexpipe", "sim", "--seconds", "2", "--switch-at", "5", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "--switch-at 5" in r.stderr
    assert not out.exists()
    r = subprocess.run(
        [sys.executable, "-m", "hexpipe", "sim", "--observations", "XYZ", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "unknown letter" in r.stderr


def test_atomic_writes_replace_whole_files_with_normal_permissions(tmp_path):
    import os

    from hexpipe import atomic

    target = tmp_path / "t.json"
    atomic.write_json({"a": 1}, target)
    mode = target.stat().st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask
    try:
        with atomic.atomic_path(target) as tmp:
            tmp.write_text("half a fi")
            raise RuntimeError("crash mid-write")
    except RuntimeError:
        pass
    assert target.read_text().strip().startswith("{") and '"a": 1' in target.read_text()
    assert [p.name for p in tmp_path.iterdir()] == ["t.json"]  # no temporary left behind


def test_headings_are_radians_everywhere_and_the_degree_flag_is_refused(tmp_path, capsys):
    """Issue 29: `hexpipe sim` took degrees while the env's reset option takes radians; the flag now
    names its unit, and the old `--heading` is refused with the value it meant, not read as radians."""
    assert main(["sim", "--seconds", "0.5", "--heading", "30", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert "--heading-rad 0.523599" in err and "Traceback" not in err and not (tmp_path / "a").exists()
    assert main(["sim", "--seconds", "0.5", "--heading-rad", "0.5236", "--out", str(tmp_path / "b")]) == 0
    trace = pd.read_parquet(tmp_path / "b" / "trace.parquet")
    assert abs(trace["yaw"].iloc[0] - 0.5236) < 0.05  # the start heading, in radians, as given
    assert "(default: 0.0)" in main_help("sim")


def main_help(command: str) -> str:
    out = subprocess.run([sys.executable, "-m", "hexpipe", command, "--help"], capture_output=True, text=True)
    return " ".join(out.stdout.split())


def test_the_registered_env_has_the_checker_and_no_step_limit():
    import gymnasium

    import hexpipe

    env = gymnasium.make(hexpipe.ENV_ID)
    chain, e = [], env
    while hasattr(e, "env"):
        chain.append(type(e).__name__)
        e = e.env
    env.close()
    assert "PassiveEnvChecker" in chain and "TimeLimit" not in chain
