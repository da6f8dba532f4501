"""The ``mubot-jax`` command line: simulate, animate, and one-line errors for bad input.

Every run here uses NoA 2 and the same short swim (``SHORT``) so that one compilation is shared by
all tests in this process.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mubot_jax as mj
from mubot_jax.cli import build_parser, main
from mubot_jax import trajectory_file
from mubot_jax.commands import swim_args

SHORT = ["--noa", "2", "--duration", "1", "--window", "0.5"]


def run_cli(argv):
    """``main(argv)`` as an exit code, including argparse's SystemExit."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


@pytest.fixture(scope="module")
def saved_swim(tmp_path_factory):
    """One ``simulate --out`` run, shared: (path, stdout)."""
    path = tmp_path_factory.mktemp("cli") / "swim.npz"
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["simulate", *SHORT, "--out", str(path)])
    assert code == 0, err.getvalue()
    return path, out.getvalue()


def test_simulate_writes_documented_npz(saved_swim):
    path, stdout = saved_swim
    assert path.is_file()
    with np.load(path, allow_pickle=False) as data:
        assert set(trajectory_file.TRAJECTORY_KEYS) <= set(data.files)
        t, q, qd, com, points = (data[k] for k in ("t", "q", "qd", "com", "points"))
        n = t.shape[0]
        assert n == 1 / (4e-3 * 10) + 1  # 1 s of samples every 10 steps of 4 ms, plus t = 0
        assert q.shape == qd.shape == (n, 2 + 4)
        assert com.shape == (n, 2)
        assert points.shape == (n, 2 + 3, 2)
        assert np.all(np.isfinite(q)) and np.all(np.isfinite(points))
        assert int(data["noa"]) == 2
        assert float(data["frequency"]) == 2.0
        np.testing.assert_allclose(data["amplitude"], [3.0, 3.0])
        np.testing.assert_allclose(data["phase"], [0.0, 0.75])
        assert str(data["hm"]) == "HM-4" and str(data["stiffness_label"]) == "H"
        np.testing.assert_allclose(float(data["stiffness"]), 1.0 / 16)
        speed, bl = float(data["speed_m_s"]), float(data["body_length_m"])
        # the chain polyline has the body length (segments + fin) at every sample
        lengths = np.linalg.norm(np.diff(points, axis=1), axis=-1).sum(axis=1)
        np.testing.assert_allclose(lengths, bl, rtol=1e-9)
    assert np.isfinite(speed) and speed > 0
    cm = re.search(r"([-\d.]+) cm/s", stdout)
    bls = re.search(r"([-\d.]+) BL/s", stdout)
    assert cm and bls, stdout
    assert float(cm.group(1)) == pytest.approx(100 * speed, abs=1e-3)
    assert float(bls.group(1)) == pytest.approx(speed / bl, abs=1e-4)
    assert "gait:" in stdout and "wrote" in stdout


def test_simulate_without_out_prints_speed_only(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run_cli(["simulate", *SHORT, "--amplitude", "3", "--phase", "0.75"]) == 0
    out = capsys.readouterr().out
    assert "cm/s" in out and "BL/s" in out and "wrote" not in out
    assert list(tmp_path.iterdir()) == []


def test_gait_flags_are_parsed():
    args = build_parser().parse_args(["simulate", "--noa", "4", "--phase-lag", "0.25", "--amplitude", "1,2,3,4",
                                      "--hm", "3", "--stiffness", "0.05"])
    model, gait, options, labels = swim_args.build(args)
    np.testing.assert_allclose(gait.phase, [0.0, 0.75, 0.5, 0.25])
    np.testing.assert_allclose(gait.amplitude, [1, 2, 3, 4])
    np.testing.assert_allclose(model.normalized_stiffness_nmm, 0.05)
    assert labels["hm"] == "HM-3" and options.duration == 6.0
    args = build_parser().parse_args(["simulate", "--noa", "2", "--ca", "0.5", "--cp", "0.7"])
    model, *_ = swim_args.build(args)
    assert (float(model.ca), float(model.cp)) == (0.5, 0.7)


def test_a_list_starting_with_a_minus_is_a_value_not_a_flag():
    """argparse before Python 3.13 read ``-1,2`` as an unknown flag ("expected one argument"); the
    CLI reads it as the value, so the flag's own check answers."""
    args = build_parser().parse_args(["simulate", "--noa", "2", "--phase", "-0.25,0", "--amplitude", "-.5,1"])
    assert (args.phase, args.amplitude) == ("-0.25,0", "-.5,1")
    with pytest.raises(SystemExit):  # a mistyped flag is still one
        build_parser().parse_args(["simulate", "--phase", "-x"])


BAD = [
    ["simulate", "--noa", "0"],
    ["simulate", "--noa", "two"],
    ["simulate", "--noa", "2", "--stiffness", "X"],
    ["simulate", "--noa", "4", "--amplitude", "1,2"],
    ["simulate", "--noa", "2", "--amplitude", "1,a"],
    ["simulate", "--noa", "2", "--phase", "0.1,0.2,0.3"],
    ["simulate", "--noa", "2", "--phase", "0.1", "--phase-lag", "0.2"],
    ["simulate", "--noa", "2", "--duration", "-1"],
    ["simulate", "--noa", "2", "--duration", "1", "--window", "2"],
    ["simulate", "--noa", "2", "--duration", "1.001"],
    ["simulate", "--noa", "2", "--hm", "7"],
    ["simulate", "--noa", "2", "--hm", "HM-9"],
    ["simulate", "--noa", "2", "--frequency", "0"],
    ["simulate", "--noa", "2", "--resistance", "-3"],
    ["simulate", "--noa", "2", "--out", "swim.txt"],
    ["simulate", "--noa", "2", "--out", "no/such/folder/swim.npz"],
    ["simulate", "--bogus"],
    ["animate", "--noa", "2"],  # --out is required
    ["animate", "--noa", "2", "--out", "swim.avi"],
    ["animate", "--from-npz", "missing.npz", "--out", "swim.gif"],
    ["animate", "--noa", "2", "--out", "swim.gif", "--fps", "0"],
    ["sweep", "--resistance", "0"],
    ["sweep", "--frequency-band", "2.5"],
    ["sweep", "--frequency-band", "3,1"],
    ["sweep", "--amplitude-max", "-1"],
    ["calibrate", "--skip-fit", "--skip-sensitivity"],
    ["calibrate", "--grid", "3"],
    ["calibrate", "--grid", "a,b"],
]


@pytest.mark.parametrize("argv", BAD, ids=[" ".join(a) for a in BAD])
def test_bad_arguments_exit_2_with_one_line(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run_cli(argv) == 2
    err = capsys.readouterr().err
    assert err.strip() and "\n" not in err.strip(), err
    assert "Traceback" not in err
    assert err.startswith("mubot-jax")
    assert list(tmp_path.iterdir()) == []


def test_mp4_without_ffmpeg_is_one_line(capsys, tmp_path, saved_swim):
    from mubot_jax.presentation.animation import ffmpeg_path

    if ffmpeg_path() is not None:
        pytest.skip("ffmpeg is installed (on PATH or through imageio-ffmpeg)")
    assert run_cli(["animate", "--from-npz", str(saved_swim[0]), "--out", str(tmp_path / "a.mp4")]) == 2
    err = capsys.readouterr().err.strip()
    assert "ffmpeg" in err and "\n" not in err


def test_console_script_bad_argument_subprocess(tmp_path):
    exe = shutil.which("mubot-jax", path=os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]))
    assert exe, "the mubot-jax console script is not installed (pip install -e .)"
    proc = subprocess.run([exe, "simulate", "--noa", "0"], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert "noa" in proc.stderr


def _gif_frames(path):
    from PIL import Image

    with Image.open(path) as im:
        return im.n_frames, im.size


def test_animate_cli_writes_gif(capsys, tmp_path, saved_swim):
    out = tmp_path / "swim.gif"
    assert run_cli(["animate", *SHORT, "--out", str(out), "--dpi", "30", "--no-progress"]) == 0
    stdout = capsys.readouterr().out
    assert "cm/s" in stdout and "wrote" in stdout
    frames, size = _gif_frames(out)
    assert frames == 26 and size == (180, 120)


def test_animate_from_npz(capsys, tmp_path, saved_swim):
    out = tmp_path / "again.gif"
    assert run_cli(["animate", "--from-npz", str(saved_swim[0]), "--out", str(out), "--dpi", "30", "--fps", "10"]) == 0
    assert _gif_frames(out)[0] == 26


def test_animate_python_api(tmp_path):
    import mubot_jax as mj
    from mubot_jax.presentation.animation import animate

    model = mj.make_model(noa=2)
    gait = mj.travelling_wave_gait(2)
    traj = mj.simulate(model, gait, options=mj.SimOptions(duration=1.0, window=0.5))
    path = animate(model, gait, traj, str(tmp_path / "api.gif"), fps=20, progress=False, dpi=30)
    assert Path(path).is_file() and _gif_frames(path)[0] == 26
    with pytest.raises(ValueError, match="gif or .mp4"):
        animate(model, gait, traj, str(tmp_path / "api.png"), progress=False)


def test_cli_optimize_usage_errors(tmp_path):
    assert run_cli(["optimize", "--noa", "0"]) == 2
    assert run_cli(["optimize", "--optimizer", "nope"]) == 2
    assert run_cli(["optimize", "--out", str(tmp_path / "x.txt")]) == 2
    assert run_cli(["optimize", "--hm", "HM-9", "--steps", "1"]) == 2


def test_one_word_per_iteration_kind(capsys):
    """EPHE updates are --updates in optimize too (as in sweep and explore), gradient steps --steps;
    the old --steps with --method ephe is read as --updates with a warning.  Checked before JAX."""
    import argparse

    from mubot_jax.cli import build_parser
    from mubot_jax.commands import UsageError
    from mubot_jax.commands.optimize import check_args

    parse = build_parser().parse_args
    args = parse(["optimize", "--method", "ephe", "--steps", "7"])
    check_args(args)
    assert (args.updates, args.steps) == (7, None) and "read as --updates" in capsys.readouterr().err
    for argv, word in ((["--method", "ephe", "--steps", "2", "--updates", "3"], "drop --steps"),
                       (["--method", "grad", "--updates", "3"], "takes --steps"),
                       (["--codesign", "fin_length", "--updates", "3"], "takes --steps")):
        with pytest.raises(UsageError, match=word):
            check_args(parse(["optimize", *argv]))
    args = parse(["optimize", "--method", "ephe", "--updates", "5"])
    check_args(args)
    assert (args.updates, args.steps) == (5, None) and capsys.readouterr().err == ""
    assert isinstance(args, argparse.Namespace)


def test_cli_optimize_ephe_writes_json(tmp_path, capsys):
    """The optimize command runs EPHE on a custom model (R, C_a/C_p, cap, band given) and writes the
    best gait in the package's one gait schema, which ``mj.gait_from_dict`` reads back."""
    out = tmp_path / "best.json"
    rc = main(["optimize", "--method", "ephe", "--noa", "1", "--updates", "2", "--rollouts", "4",
               "--duration", "0.2", "--window", "0.1", "--resistance", "8", "--ca", "0.9", "--cp", "0.4",
               "--amplitude-max", "2", "--frequency-band", "1,2", "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert text.count("update ") == 2
    doc = json.loads(out.read_text())
    assert doc["method"] == "ephe" and len(doc["gait"]["amplitude_V"]) == 1 and len(doc["best_curve_m_s"]) == 2
    assert doc["resistance"] == 8.0 and doc["ca"] == 0.9 and doc["cp"] == 0.4 and doc["hm"] == ""
    assert doc["amplitude_max"] == 2.0 and doc["frequency_band"] == [1.0, 2.0]
    gait = mj.gait_from_dict(doc["gait"])
    assert 0 < float(gait.amplitude[0]) < 2.0 and 1.0 < float(gait.frequency) < 2.0


def test_output_paths_that_cannot_be_written_get_one_line(tmp_path, capsys):
    """--out naming a file where a folder is needed, a path under a file, or a folder where a file
    is needed: exit 2 with one line that names the path, before any simulation."""
    from mubot_jax.cli import main

    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    a_dir = tmp_path / "swim.npz"
    a_dir.mkdir()
    figs = tmp_path / "sweepdir"
    cases = [
        (["sweep", "--quick", "--out", str(a_file)], "is a file"),
        (["sweep", "--quick", "--out", str(a_file / "sub")], "is a file"),
        (["simulate", "--noa", "2", "--duration", "0.2", "--out", str(a_dir)], "is a folder"),
        (["simulate", "--noa", "2", "--duration", "0.2", "--out", str(a_file / "x.npz")], "is a file"),
    ]
    for argv, what in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and what in err[0], (argv, err)
    from mubot_jax.io import ensure_folder

    figs.mkdir()
    (figs / "figures").write_text("not a folder")
    with pytest.raises(ValueError, match="is a file"):
        ensure_folder(figs / "figures")


def test_the_command_is_named_as_argparse_reads_it(tmp_path, capsys):
    """The name the stop line uses is argparse's: a global flag's value before the command, or a
    prefix of the flag, is not taken for the command."""
    missing = str(tmp_path / "none")
    for argv in (["--compile-cache", "off", "report", missing], ["--compile", "off", "report", missing],
                 ["--compile-cache=off", "--quiet-compile", "report", missing]):
        seen = []
        assert main(argv, on_parsed=seen.append) == 2, argv
        assert seen == ["report"], argv
        capsys.readouterr()


@pytest.mark.parametrize("sig,code,word", [("SIGTERM", 143, "terminated"), ("SIGINT", 130, "interrupted")])
def test_a_signal_ends_a_sweep_at_once_with_one_line(tmp_path, sig, code, word):
    """SIGTERM and Ctrl-C (SIGINT) are answered within seconds even mid-compile or mid-update (the
    work runs off the main thread): one line, exit 143 / 130, no traceback, and rerunning the same
    command finishes the sweep from the folder left behind."""
    import signal
    import time

    out = tmp_path / "sig"
    # a global flag's value before the command is not taken for the command's name in the line
    cmd = [sys.executable, "-m", "mubot_jax.cli", "--compile-cache", os.environ["MUBOT_JAX_CACHE_DIR"], "sweep",
           "--quick", "--no-progress", "--out", str(out)]
    # a shell without job control starts background jobs with SIGINT ignored, and Python keeps an
    # ignored SIGINT ignored: give the child the default disposition, as a terminal's Ctrl-C finds it
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while not (out / "settings.json").exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)  # inside the first compile or update
    assert proc.poll() is None, "the sweep ended before the signal"
    sent = time.monotonic()
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=120)
    assert time.monotonic() - sent < 5.0, "the signal took more than 5 s to act"
    assert proc.returncode == code, err
    from mubot_jax.cli import is_compile_notice

    lines = [ln for ln in err.strip().splitlines() if ln.strip() and not is_compile_notice(ln)]
    assert lines == [f"mubot-jax sweep: {word} (rerun the same command to continue)"], err
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr


def test_the_compile_cache_serves_the_second_run_and_can_be_turned_off(tmp_path):
    """The first `simulate` fills the persistent cache; the second adds nothing (every kernel is
    served from it); `--compile-cache off` writes no cache at all."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}
    cache = tmp_path / "cache"
    cmd = [sys.executable, "-m", "mubot_jax.cli", "--compile-cache", str(cache), "simulate", "--noa", "1",
           "--duration", "0.2", "--window", "0.1"]
    first = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert first.returncode == 0, first.stderr
    entries = sorted(p.name for p in cache.iterdir())
    assert entries, "nothing was cached"
    second = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert second.returncode == 0 and sorted(p.name for p in cache.iterdir()) == entries
    assert second.stdout.splitlines()[-1] == first.stdout.splitlines()[-1]  # the same speed
    off = tmp_path / "off"
    env_off = {**env, "MUBOT_JAX_CACHE_DIR": str(off)}
    cmd_off = [a if a != str(cache) else "off" for a in cmd]
    assert subprocess.run(cmd_off, capture_output=True, text=True, env=env_off, timeout=300).returncode == 0
    assert not off.exists()


def test_a_slow_compile_is_announced_with_its_time():
    import io

    import jax.numpy as jnp

    from mubot_jax import xla
    from mubot_jax.cli import _CompileNotices, is_compile_notice

    stream = io.StringIO()
    notices = _CompileNotices(stream)
    notices.DELAY_S = 0.0  # announce at once (the CLI waits a second, so quick loads stay silent)
    f = xla.jit(lambda x: jnp.sin(x) * 2)
    with xla.watch_compiles(notices):
        f(jnp.ones(3)).block_until_ready()
        f(jnp.ones(3)).block_until_ready()  # compiled already: no second notice
    lines = stream.getvalue().splitlines()
    assert len(lines) == 2 and lines[0].startswith("compiling <lambda>") and "compiled in" in lines[1], lines
    assert all(is_compile_notice(ln) for ln in lines)


def test_a_gradient_compile_is_announced_with_what_it_usually_takes():
    """The gradient kernel's compile is minutes on two cores: its notice says so before it starts,
    so that a user knows what the silence is (the rollouts' seconds-long compiles need no estimate)."""
    import io

    from mubot_jax.cli import _CompileNotices, is_compile_notice

    stream = io.StringIO()
    notices = _CompileNotices(stream)
    notices.DELAY_S = 0.0
    notices("start", "batched_gradient_kernel", 0.0)
    notices("done", "batched_gradient_kernel", 95.0)
    notices("start", "batched_reward_kernel", 0.0)
    notices("done", "batched_reward_kernel", 12.0)
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("compiling the batched gradient… (typically 1–4 min on two CPU cores;"), lines
    assert lines[2] == "compiling the batched rollouts… (once per shape; the next run loads it from the compile cache)"
    assert all(is_compile_notice(ln) for ln in lines) and len(lines) == 4
    notices("start", "forward_gait_gradient_kernel", 0.0)
    assert stream.getvalue().splitlines()[-1].startswith(
        "compiling the refinement's gradient… (typically 5–20 s on two CPU cores;")


def test_compile_notices_go_above_a_progress_bar_not_into_it(monkeypatch):
    """A notice printed while a bar is drawn on the same stream gets a line of its own: the bar is
    cleared, the notice written and the bar redrawn below it (before, it was glued to the bar)."""
    import io

    import jax.numpy as jnp
    from tqdm.auto import tqdm

    from mubot_jax import xla
    from mubot_jax.cli import _CompileNotices

    monkeypatch.setenv("TQDM_MININTERVAL", "0")  # draw every update, so the stream shows each step
    stream = io.StringIO()
    notices = _CompileNotices(stream)
    notices.DELAY_S = 0.0
    bar = tqdm(total=2, desc="EPHE updates", file=stream)
    bar.update(1)
    with xla.watch_compiles(notices):
        xla.jit(lambda x: jnp.cos(x) * 3)(jnp.ones(4)).block_until_ready()
    bar.update(1)
    bar.close()
    visible = [ln.rsplit("\r", 1)[-1] for ln in stream.getvalue().split("\n")]  # what a terminal shows
    notices_seen = [ln for ln in visible if "compil" in ln]
    assert len(notices_seen) == 2 and all(ln.startswith(("compiling <lambda>", "<lambda>: compiled"))
                                          for ln in notices_seen), visible
    assert visible[-2].startswith("EPHE updates: 100%")  # the bar is redrawn below the notices


def _printed_speed_cm_s(text: str) -> float:
    return float([ln for ln in text.splitlines() if ln.startswith("speed:")][0].split()[1])


def test_optimize_output_feeds_simulate_and_animate_with_gait(tmp_path, capsys):
    """`optimize --out best.json` → `simulate --gait best.json` swims the optimiser's robot (HM-3,
    C_f 0.1: not the defaults), gait and swim: with no other flag the speed printed is the one
    optimize recorded; a model flag typed overrides the file's value and is reported."""
    best = tmp_path / "best.json"
    swim = ["--duration", "0.4", "--window", "0.2"]
    robot = ["--noa", "1", "--hm", "3", "--cf", "0.1"]
    assert run_cli(["optimize", "--method", "ephe", *robot, *swim, "--quiet-compile", "--updates", "1",
                    "--rollouts", "4", "--out", str(best)]) == 0
    doc = json.loads(best.read_text())
    assert doc["model"]["ca"] == 1.0 and doc["model"]["cp"] == 0.5 and doc["model"]["cf"] == 0.1
    capsys.readouterr()
    assert run_cli(["simulate", "--gait", str(best), "--quiet-compile"]) == 0
    out = capsys.readouterr().out
    assert "the robot, gait and swim of this optimize result" in out and "overridden" not in out
    assert "HM-3 (Ca 1, Cp 0.5)" in out and "swim: 0.4 s" in out
    assert _printed_speed_cm_s(out) == pytest.approx(100 * doc["best_reward_m_s"], rel=1e-6, abs=1e-3)
    # typed flags win, and say so: HM-4 is another robot, so another speed
    assert run_cli(["simulate", "--gait", str(best), "--hm", "4", "--quiet-compile"]) == 0
    out = capsys.readouterr().out
    assert "overridden by the flags given: --hm HM-4 (the file's HM-3)" in out and "HM-4 (Ca 1, Cp 1)" in out
    assert _printed_speed_cm_s(out) != pytest.approx(100 * doc["best_reward_m_s"], rel=1e-3)
    assert run_cli(["simulate", "--gait", str(best), "--noa", "2"]) == 2  # the gait has one amplitude
    assert "NoA=1, but --noa 2 was given" in capsys.readouterr().err
    common = ["--noa", "1", *swim, "--quiet-compile"]
    gif = tmp_path / "best.gif"
    assert run_cli(["animate", *common, "--gait", str(best), "--out", str(gif), "--dpi", "20", "--no-progress"]) == 0
    assert gif.is_file()


def test_arguments_are_parsed_and_checked_before_jax_loads():
    """A mistyped flag, a bad value and --help are answered without importing JAX (which takes
    seconds): the parser and its defaults need only mubot_jax.defaults."""
    code = (
        "import sys\n"
        "from mubot_jax.cli import build_parser\n"
        "p = build_parser()\n"
        "for argv in (['simulate', '--bogus'], ['sweep', '--seed', '-1'], ['simulate', '--noa', '0'], ['sweep', '--help']):\n"
        "    try:\n"
        "        p.parse_args(argv)\n"
        "    except SystemExit:\n"
        "        pass\n"
        "print('jax' in sys.modules, 'jaxlib' in sys.modules)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "False False", proc.stdout
    from mubot_jax.defaults import AMPLITUDE_MAX

    # --help shows the API's defaults
    assert "default 2,4,6" in proc.stdout and f"default {AMPLITUDE_MAX:g}" in proc.stdout


def test_the_cli_defaults_are_the_apis():
    """mubot_jax.defaults is the one source: what the parser shows is what the API uses."""
    import mubot_jax as mj
    from mubot_jax.optimise import ephe, gradient_ascent as ga, policy_search as ps
    from mubot_jax.study.sweep import SweepSettings

    args = build_parser().parse_args(["sweep"])
    d = SweepSettings().protocol
    assert (d.amplitude_max, d.frequency_min, d.frequency_max) == (ephe.AMPLITUDE_MAX, ephe.FREQUENCY_MIN,
                                                                   ephe.FREQUENCY_MAX)
    o = build_parser().parse_args(["optimize"])
    assert (o.rollouts, o.lr, o.dt, o.duration, o.window, o.resistance) == (
        ephe.DEFAULT_ROLLOUTS, ga.DEFAULT_LEARNING_RATE, mj.SimOptions().dt, mj.SimOptions().duration,
        mj.SimOptions().window, float(mj.make_model(noa=2).resistance))
    assert args.out is None and ps.DEFAULT_UPDATES == d.updates


def test_version_flag(capsys):
    import mubot_jax

    assert run_cli(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"mubot-jax {mubot_jax.__version__}"


def test_a_bare_mubot_jax_prints_the_commands(capsys):
    assert run_cli([]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: mubot-jax") and all(c in err for c in ("sweep", "simulate", "explore", "optimize"))
