"""The bad inputs and faults of the reliability audit (issue: "nothing lost, nothing silently wrong,
one line for every mistake"), as data: ``tests/test_reliability.py`` checks each one, and
``tests/reliability_report.py`` runs them all and writes the table in ``docs/reliability.md``.

Every CLI case must end with exit code 2 (or the code given) and ONE line on stderr that contains
the fragment, before any simulation; every API case must raise ``ValueError`` whose message contains
the fragment (the argument it names).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np

from mubot_jax.study.grid import format_range

#: the accepted voltage caps, a factor 1000 either side of the package's fitted cap
CAP_RANGE = format_range("cap")

#: a sweep small enough to run in seconds (NoA 1, one case, 0.4-s swims; without the refinement,
#: whose gradient compile would be most of the run)
TINY_SWEEP = ["--noa", "1", "--stiffness", "H", "--hm", "4", "--repeats", "1", "--updates", "3", "--rollouts", "4",
              "--elite", "2", "--duration", "0.4", "--window", "0.2", "--no-progress", "--no-refine"]
SHORT = ["--noa", "2", "--duration", "0.2", "--window", "0.1"]


def prepare_inputs(folder: Path) -> None:
    """The files the CLI cases point at (relative paths: the cases run with ``folder`` as cwd)."""
    folder = Path(folder)
    (folder / "afile").write_text("x")
    (folder / "dir.npz").mkdir()
    (folder / "dir.gif").mkdir()
    good = dict(noa=2, frequency=2.0, amplitude=[1.0, 1.0], phase=[0.0, 0.0], speed_m_s=0.0, body_length_m=0.1)
    np.savez(folder / "empty.npz", t=np.zeros(0), com=np.zeros((0, 2)), points=np.zeros((0, 5, 2)), **good)
    np.savez(folder / "badshape.npz", t=np.arange(5.0), com=np.zeros((5, 2)), points=np.zeros((5, 3)), **good)
    np.savez(folder / "zerobl.npz", t=np.arange(5.0), com=np.zeros((5, 2)), points=np.zeros((5, 5, 2)),
             **{**good, "body_length_m": 0.0})
    (folder / "notnpz.npz").write_text("not a zip")
    (folder / "nogait.json").write_text('{"x": 1}')
    (folder / "adir.json").mkdir()
    (folder / "anexplore" / "points").mkdir(parents=True)
    (folder / "oldcodesign.json").write_text('{"method": "codesign", "noa": 1, "gait": {"amplitude_V": [1], '
                                             '"phase_cycles": [0], "frequency_Hz": 2.0}}')
    (folder / "notjson.json").write_text("{not json")
    (folder / "gait3.json").write_text('{"noa": 3, "gait": {"amplitude_V": [1, 1, 1], "phase_cycles": [0, 0.2, 0.4], '
                                       '"frequency_Hz": 2.0}}')
    (folder / "rep" / "cases").mkdir(parents=True)
    (folder / "rep" / "cases" / "noa2_H_HM-4.json").write_text("{}")
    (folder / "gait2d.json").write_text('{"amplitude_V": [[1, 2], [3, 4]], "phase_cycles": [[0, 0.2], [0, 0.2]], '
                                        '"frequency_Hz": [2.0, 2.0]}')  # a batch of two gaits, not one
    # a case record complete but for the thrusts, which the report indexes by mechanism
    summary = dict(best_repeat=0, speed_cm_s=5.0, speed_BL_s=0.5, speed_cm_s_mean=5.0, frequency_Hz=2.0,
                   wavelength_m=0.1, waves_per_segment=0.2, thrust_total_N="abc", tail_torque_rms_Nm=None,
                   drag_thrust_per_link_N=None, balancing_mechanism=None)
    record = {"case": {"name": "noa2_H_HM-4", "noa": 2, "stiffness": "H", "hm": "HM-4"}, "summary": summary,
              "repeats": [{"final_speed_cm_s": 5.0, "best_gait": {}}]}
    (folder / "textthrust" / "cases").mkdir(parents=True)
    (folder / "textthrust" / "cases" / "noa2_H_HM-4.json").write_text(json.dumps(record))


def _proc(path: str) -> str:
    """A path under /proc (unwritable even for root) on Linux; elsewhere a path under a file."""
    return f"/proc/{path}" if sys.platform.startswith("linux") else f"afile/{path}"


#: (what, argv, exit code, fragment of the one line)
CLI_CASES = [
    # bad numbers (the audit's item 7)
    ("swim of 2.5e9 steps", ["simulate", "--duration", "1e7"], 2, "steps"),
    ("seed beyond 64 bits (sweep)", ["sweep", "--quick", "--seed", "1" + "0" * 23, "--out", "s1"], 2, "seed must be"),
    ("seed beyond 64 bits (optimize)", ["optimize", "--seed", "1" + "0" * 23], 2, "seed must be"),
    ("negative seed", ["optimize", "--seed", "-1"], 2, "seed must be"),
    ("fps 1e-9", ["animate", *SHORT, "--fps", "1e-9", "--out", "a.gif"], 2, "--fps"),
    ("dpi 100000", ["animate", *SHORT, "--dpi", "100000", "--out", "a.gif"], 2, "--dpi"),
    ("npz with no samples", ["animate", "--from-npz", "empty.npz", "--out", "a.gif"], 2, "no samples"),
    ("npz with wrong point shape", ["animate", "--from-npz", "badshape.npz", "--out", "a.gif"], 2, "points of shape"),
    ("npz with zero body length", ["animate", "--from-npz", "zerobl.npz", "--out", "a.gif"], 2, "body_length_m"),
    ("npz that is not an npz", ["animate", "--from-npz", "notnpz.npz", "--out", "a.gif"], 2, "cannot read"),
    ("report on a case JSON of {}", ["report", "rep"], 2, "noa2_H_HM-4.json"),
    ("NoA 100000", ["simulate", "--noa", "100000"], 2, "NoA must be in 1..32"),
    ("dt 1e-8 (1.5e9 steps)", ["simulate", "--dt", "1e-8"], 2, "refused"),
    ("10^8 restarts", ["optimize", "--restarts", "100000000"], 2, "refused"),
    ("10^8 EPHE restarts", ["optimize", "--method", "ephe", "--restarts", "100000000"], 2, "refused"),
    ("grad with 0 steps", ["optimize", "--method", "grad", "--steps", "0"], 2, "--steps"),
    ("0 restarts", ["optimize", "--restarts", "0"], 2, "--restarts"),
    ("0 rollouts", ["optimize", "--method", "ephe", "--rollouts", "0"], 2, "--rollouts"),
    ("calibrate grid 2,inf", ["calibrate", "--grid", "2,inf"], 2, "--grid"),
    ("calibrate grid 2,2", ["calibrate", "--grid", "2,2"], 2, "--grid"),
    ("calibrate --out ''", ["calibrate", "--out", ""], 2, "empty path"),
    ("sweep --out ''", ["sweep", "--out", ""], 2, "empty path"),
    ("simulate --out ''", ["simulate", "--out", ""], 2, "empty path"),
    ("report ''", ["report", ""], 2, "empty path"),
    ("report on an explore folder", ["report", "anexplore"], 2, "explore folder"),
    ("--compile-cache an unusable folder", ["--compile-cache", _proc("cachex"), "simulate", "--duration", "0.1",
                                            "--window", "0.1"], 2, "cannot be used as the compile cache"),
    ("drive of 1e9 Hz at 4 ms", ["simulate", "--frequency", "1e9", *SHORT], 2, "not resolved"),
    ("frequency band beyond the step", ["sweep", "--quick", "--dt", "0.05", "--frequency-band", "1,5", "--out", "s2"],
     2, "not resolved"),
    ("amplitude cap inf", ["sweep", "--quick", "--amplitude-max", "inf", "--out", "s3"], 2, "finite"),
    ("frequency band 0.5,inf", ["sweep", "--quick", "--frequency-band", "0.5,inf", "--out", "s4"], 2, "finite"),
    ("sweep of 10^7 updates", ["sweep", "--updates", "10000000", "--out", "s5"], 2, "refused"),
    ("--gait file without a gait", ["simulate", "--gait", "nogait.json"], 2, "amplitude_V"),
    ("--gait file that is not JSON", ["simulate", "--gait", "notjson.json"], 2, "not valid JSON"),
    ("--gait file of another NoA", ["simulate", "--noa", "2", "--gait", "gait3.json"], 2, "--noa 3"),
    ("--gait file missing", ["animate", "--gait", "missing.json", "--out", "a.gif"], 2, "no such file"),
    ("--gait a folder", ["simulate", "--gait", "adir.json"], 2, "is a folder"),
    ("--gait co-design file without its model", ["simulate", "--gait", "oldcodesign.json"], 2, "rerun"),
    ("--gait file of 2-D amplitudes", ["simulate", "--noa", "2", "--gait", "gait2d.json"], 2,
     "'gait2d.json': amplitude_V must be"),
    ("--from-npz a folder", ["animate", "--from-npz", "dir.npz", "--out", "a.gif"], 2, "is a folder"),
    ("report on a case record whose thrust is text", ["report", "textthrust"], 2, "summary.thrust_total_N"),
    ("calibrate grid -1,2 (a value starting with a minus)", ["calibrate", "--grid", "-1,2"], 2,
     f"--grid: needs at least two distinct voltage caps, each in {CAP_RANGE}"),
    ("calibrate grid 1e308,2", ["calibrate", "--grid", "1e308,2"], 2, f"each in {CAP_RANGE}"),
    ("reproduce --only ''", ["reproduce", "--only", ""], 2, "selects nothing; give a comma list of: default"),
    ("reproduce --only of unknown names", ["reproduce", "--only", "bogus"], 2, "unknown variant"),
    ("explore grid K̂b 1e30", ["explore", "--grid", "stiffness=1e30", "--out", "e1"], 2,
     f"must be in {format_range('stiffness')}"),
    ("explore grid C_d 1e308", ["explore", "--grid", "cd=1e308", "--out", "e2"], 2, f"must be in {format_range('cd')}"),
    ("explore grid cap 1e6 V", ["explore", "--grid", "cap=1e6", "--out", "e3"], 2, f"must be in {CAP_RANGE}"),
    ("co-design bounds AR 1e-9:1e9", ["optimize", "--codesign", "aspect_ratio", "--design-bounds",
                                      "aspect_ratio=1e-9:1e9", "--steps", "1"], 2, "leave the accepted 0.001..4000"),
    ("co-design bounds K̃b up to 10 N·m/rad", ["optimize", "--codesign", "joint_stiffness", "--design-bounds",
                                            "joint_stiffness=1e-4:10", "--steps", "1"], 2, "leave the accepted"),
    ("--num-processes 0", ["--coordinator", "localhost:1", "--num-processes", "0", "--process-id", "0", "sweep",
                           "--quick"], 2, "--num-processes: must be an integer in 1..4096"),
    ("--process-id without --coordinator", ["--process-id", "1", "sweep", "--quick"], 2, "go together"),
    ("--process-id beyond --num-processes", ["--coordinator", "localhost:1", "--num-processes", "2", "--process-id",
                                            "5", "sweep", "--quick"], 2, "--process-id must be in 0..1"),
    ("merge of one folder", ["merge", "m", "rep"], 2, "at least two folders"),
    ("merge of folders that are no studies", ["merge", "m", "rep", "anexplore"], 2, "no settings.json"),
    # output paths (the audit's item 6)
    ("sweep --out an existing file", ["sweep", "--quick", "--out", "afile"], 2, "is a file"),
    ("sweep --out a path under a file", ["sweep", "--quick", "--out", "afile/sub"], 2, "is a file"),
    ("calibrate --out an existing file", ["calibrate", "--out", "afile"], 2, "is a file"),
    ("calibrate --out a path under a file", ["calibrate", "--out", "afile/sub"], 2, "is a file"),
    ("simulate --out DIR.npz", ["simulate", *SHORT, "--out", "dir.npz"], 2, "is a folder"),
    ("animate --out DIR.gif", ["animate", *SHORT, "--out", "dir.gif"], 2, "is a folder"),
    ("simulate --out under a file", ["simulate", *SHORT, "--out", "afile/x.npz"], 2, "is a file"),
    ("simulate --out unwritable", ["simulate", *SHORT, "--out", _proc("x.npz")], 2, "cannot write in"),
    ("animate --out unwritable", ["animate", *SHORT, "--out", _proc("x.gif")], 2, "cannot write in"),
    ("optimize --out unwritable", ["optimize", "--steps", "1", "--out", _proc("x.json")], 2, "cannot write in"),
    ("sweep --out unwritable", ["sweep", "--quick", "--out", _proc("sweepx")], 2, "sweepx"),
    ("pareto --out an existing file", ["pareto", "--out", "afile"], 2, "is a file"),
    ("pareto --out a path under a file", ["pareto", "--out", "afile/sub"], 2, "is a file"),
    ("pareto --out unwritable", ["pareto", "--out", _proc("paretox")], 2, "paretox"),
]


def api_cases():
    """(what, thunk, fragment): each thunk must raise ValueError whose message holds the fragment."""
    import jax
    import jax.numpy as jnp

    import mubot_jax as mj
    from mubot_jax.optimise import codesign, ephe, gradient_ascent as ga, policy_search as ps
    from mubot_jax.physics import gradients as gr
    from mubot_jax.study.sweep import SweepSettings

    m2 = mj.make_model(noa=2)
    g2 = mj.travelling_wave_gait(2)
    o = mj.SimOptions(duration=0.2, window=0.1)
    cfg = ephe.EPHEConfig(noa=2, rollouts=4, elite=2)
    st = ephe.init(jax.random.PRNGKey(0), cfg)
    z = ephe.ask(st, jax.random.PRNGKey(1), cfg)
    gb = mj.make_gait(np.ones((3, 2)), np.zeros((3, 2)), np.full(3, 2.0))
    nan = float("nan")
    return [
        ("make_model(hm=7)", lambda: mj.make_model(noa=2, hm=7), "hm"),
        ("make_model(noa=0)", lambda: mj.make_model(noa=0), "noa"),
        ("make_model(noa=2.5)", lambda: mj.make_model(noa=2.5), "noa"),
        ("make_model(stiffness=-1)", lambda: mj.make_model(noa=2, stiffness=-1), "stiffness"),
        ("make_model(stiffness=None)", lambda: mj.make_model(noa=2, stiffness=None), "stiffness"),
        ("make_model(ca=nan)", lambda: mj.make_model(noa=2, ca=nan), "ca"),
        ("make_model(ca=-1)", lambda: mj.make_model(noa=2, ca=-1), "ca"),
        ("make_model(ca='a')", lambda: mj.make_model(noa=2, ca="a"), "ca"),
        ("make_model(cf=inf)", lambda: mj.make_model(noa=2, cf=float("inf")), "cf"),
        ("make_model(ar=0)", lambda: mj.make_model(noa=2, ar=0), "ar"),
        ("make_model(stiffness_scale='x')", lambda: mj.make_model(noa=2, stiffness_scale="x"), "stiffness_scale"),
        ("make_model(pressure_planes='x')", lambda: mj.make_model(noa=2, pressure_planes="x"), "pressure_planes"),
        ("make_model(resistance=0)", lambda: mj.make_model(noa=2, resistance=0), "resistance"),
        ("make_model(resistance=[1, 2])", lambda: mj.make_model(noa=2, resistance=[1.0, 2.0]), "resistance"),
        ("make_model(bogus=1)", lambda: mj.make_model(noa=2, bogus=1), "bogus"),
        ("make_gait(amplitude with NaN)", lambda: mj.make_gait([nan, 1], [0, 0], 2), "amplitude"),
        ("make_gait(3 phases for NoA 2)", lambda: mj.make_gait([1, 1], [0, 0, 0], 2), "phase"),
        ("make_gait(frequency -1)", lambda: mj.make_gait([1, 1], [0, 0], -1), "frequency"),
        ("make_gait(2 frequencies, 1 gait)", lambda: mj.make_gait([1, 1], [0, 0], [1, 2]), "frequency"),
        ("make_gait(amplitude 'a')", lambda: mj.make_gait(["a", 1], [0, 0], 2), "amplitude"),
        ("make_gait(no actuators)", lambda: mj.make_gait([], [], 2), "amplitude"),
        ("make_gait(batch 3 vs 2)", lambda: mj.make_gait(np.ones((3, 2)), np.zeros((2, 2)), np.ones(3)), "phase"),
        ("travelling_wave_gait(0)", lambda: mj.travelling_wave_gait(0), "noa"),
        ("gait_from_dict({})", lambda: mj.gait_from_dict({}), "amplitude_V"),
        ("vector_to_gait(3 entries)", lambda: mj.vector_to_gait(np.ones(3)), "2·NoA"),
        ("SimOptions(dt=0)", lambda: mj.SimOptions(dt=0), "dt"),
        ("SimOptions(dt='a')", lambda: mj.SimOptions(dt="a"), "dt"),
        ("SimOptions(method='x')", lambda: mj.SimOptions(method="x"), "integrator"),
        ("SimOptions(save_every=0)", lambda: mj.SimOptions(save_every=0), "save_every"),
        ("SimOptions(duration=1e7)", lambda: mj.SimOptions(duration=1e7), "steps"),
        ("SimOptions(window > duration)", lambda: mj.SimOptions(duration=1.0, window=2.0), "window"),
        ("reward(gait of NoA 3, model NoA 2)", lambda: mj.reward(m2, mj.travelling_wave_gait(3), options=o), "NoA"),
        ("reward(a batch of gaits)", lambda: mj.reward(m2, gb, options=o), "batch_rewards"),
        ("reward(options=dict)", lambda: mj.reward(m2, g2, options={"dt": 1}), "options"),
        ("reward(model=None)", lambda: mj.reward(None, g2, options=o), "model"),
        ("simulate(gait of NoA 3)", lambda: mj.simulate(m2, mj.travelling_wave_gait(3), options=o), "NoA"),
        ("batch_rewards(one gait)", lambda: mj.batch_rewards(m2, g2, o), "batch"),
        ("batch_rewards(NoA 3 model, NoA 2 gaits)", lambda: mj.batch_rewards(mj.make_model(noa=3), gb, o), "NoA"),
        ("reward_and_grad(gait of NoA 3)", lambda: gr.reward_and_grad(m2, mj.travelling_wave_gait(3), o), "NoA"),
        ("stack_models([])", lambda: mj.stack_models([]), "at least one"),
        ("stack_models(NoA 2 and 3)", lambda: mj.stack_models([m2, mj.make_model(noa=3)]), "noa"),
        ("rest_state(4 joint angles, NoA 2)", lambda: mj.rest_state(m2, joint_angles=[0, 0, 0, 0]), "joint_angles"),
        ("EPHEConfig(rollouts=0)", lambda: ephe.EPHEConfig(noa=2, rollouts=0), "rollouts"),
        ("EPHEConfig(elite > rollouts)", lambda: ephe.EPHEConfig(noa=2, rollouts=4, elite=10), "elite"),
        ("EPHEConfig(noa=0)", lambda: ephe.EPHEConfig(noa=0), "noa"),
        ("EPHEConfig(amplitude_max=inf)", lambda: ephe.EPHEConfig(noa=2, amplitude_max=float("inf")), "amplitude_max"),
        ("EPHEConfig(frequency band 3..1)", lambda: ephe.EPHEConfig(noa=2, frequency_min=3, frequency_max=1), "frequency"),
        ("EPHEConfig(negative_rewards='x')", lambda: ephe.EPHEConfig(noa=2, negative_rewards="x"), "negative_rewards"),
        ("EPHEConfig(sigma_floor=-1)", lambda: ephe.EPHEConfig(noa=2, sigma_floor=-1), "sigma_floor"),
        ("ephe.init(key=3)", lambda: ephe.init(3, cfg), "key"),
        ("ephe.tell(3 rewards for 4 samples)", lambda: ephe.tell(st, z, jnp.ones(3), cfg), "rewards"),
        ("ephe.tell(5 rewards for 4 samples)", lambda: ephe.tell(st, z, jnp.ones(5), cfg), "rewards"),
        ("ephe.tell(z of dim 3)", lambda: ephe.tell(st, jnp.ones((4, 3)), jnp.ones(4), cfg), "z must"),
        ("ephe.ask(state of another NoA)", lambda: ephe.ask(st, jax.random.PRNGKey(1), ephe.EPHEConfig(noa=3)), "state"),
        ("ephe.batch_tell(3 rewards for 4 samples)",
         lambda: ephe.batch_tell(ephe.batch_init(jnp.stack([jax.random.PRNGKey(0)] * 2), cfg), jnp.ones((2, 4, 4)),
                                 jnp.ones((2, 3)), cfg), "rewards"),
        ("optimize_gait_ephe(restarts=0)", lambda: ps.optimize_gait_ephe(m2, o, restarts=0, updates=1), "restarts"),
        ("optimize_gait_ephe(updates=0)", lambda: ps.optimize_gait_ephe(m2, o, restarts=1, updates=0), "updates"),
        ("optimize_gait(restarts=-1)", lambda: ga.optimize_gait(m2, o, restarts=-1, steps=1), "restarts"),
        ("optimize_gait(learning_rate=nan)", lambda: ga.optimize_gait(m2, o, restarts=1, steps=1, learning_rate=nan),
         "learning_rate"),
        ("optimize_gait(optimizer='x')", lambda: ga.optimize_gait(m2, o, restarts=1, steps=1, optimizer="x"), "optimizer"),
        ("SweepSettings(seed=2**70)", lambda: SweepSettings(seed=2**70), "seed"),
        ("SweepSettings(seed=-1)", lambda: SweepSettings(seed=-1), "seed"),
        ("SweepSettings(seed=1.5)", lambda: SweepSettings(seed=1.5), "seed"),
        ("SweepSettings(noa=(0,))", lambda: SweepSettings(noa=(0,)), "noa"),
        ("SweepSettings(noa=(2, 2))", lambda: SweepSettings(noa=(2, 2)), "noa"),
        ("SweepSettings(hm=(5,))", lambda: SweepSettings(hm=(5,)), "hm"),
        ("SweepSettings(stiffness=('X',))", lambda: SweepSettings(stiffness=("X",)), "stiffness"),
        ("SweepSettings(repeats=True)", lambda: SweepSettings(repeats=True), "repeats"),
        ("SweepSettings(duration=nan)", lambda: SweepSettings(duration=nan), "duration"),
        ("SweepSettings(dt=1e-9)", lambda: SweepSettings(dt=1e-9), "steps"),
        ("SweepSettings(negative_rewards='x')", lambda: SweepSettings(negative_rewards="x"), "negative_rewards"),
        ("SweepSettings(cd=-1)", lambda: SweepSettings(cd=-1), "cd"),
        ("SweepSettings(amplitude_max=inf)", lambda: SweepSettings(amplitude_max=float("inf")), "amplitude_max"),
        ("SweepSettings(dt=0.05 with f up to 2.5 Hz)", lambda: SweepSettings(dt=0.05, duration=6.0, window=2.0),
         "not resolved"),
        # mismatched or mistyped arguments that raised IndexError/AttributeError/TypeError, or ran
        ("diagnose(trajectory of NoA 4, model NoA 2)",
         lambda: mj.diagnose(m2, g2, mj.Trajectory(np.zeros(3), np.zeros((3, 8)), np.zeros((3, 8)), np.zeros((3, 2)))),
         "NoA=2"),
        ("reward_and_grad(model=None)", lambda: gr.reward_and_grad(None, g2, o), "model"),
        ("optimize_gait_ephe(config='ephe')", lambda: ps.optimize_gait_ephe(m2, o, config="ephe", updates=1), "config"),
        ("optimize_gait(key=5)", lambda: ga.optimize_gait(m2, o, key=5, restarts=1, steps=1), "key"),
        ("optimize_gait(z0 with NaN)", lambda: ga.optimize_gait(m2, o, z0=np.full((1, 4), nan), restarts=1, steps=1),
         "z0"),
        ("simulate(state='bogus')", lambda: mj.simulate(m2, g2, o, state="bogus"), "state"),
        ("reward(state of a NoA 4 model)", lambda: mj.reward(m2, g2, o, mj.rest_state(mj.make_model(noa=4))), "state"),
        ("reward(a 1e9 Hz drive at dt 4 ms)", lambda: mj.reward(m2, mj.make_gait([1, 1], [0, 0], 1e9), o),
         "not resolved"),
        ("batch_rewards(1e9 Hz in a batch)",
         lambda: mj.batch_rewards(m2, mj.make_gait(np.ones((2, 2)), np.zeros((2, 2)), [2.0, 1e9]), o), "not resolved"),
        ("batch_rewards(a list of gaits)", lambda: mj.batch_rewards(m2, [g2, g2], o), "stack_gaits"),
        ("stack_gaits(NoA 2 and 3)", lambda: mj.stack_gaits([g2, mj.travelling_wave_gait(3)]), "NoA"),
        ("make_gait(complex amplitude)", lambda: mj.make_gait([1 + 2j, 1], [0, 0], 2), "amplitude"),
        ("make_gait(True as volts)", lambda: mj.make_gait([True, 1.0], [0, 0], 2), "amplitude"),
        ("EPHEConfig(noa=True)", lambda: ephe.EPHEConfig(noa=True), "noa"),
        ("EPHEConfig(sigma_floor=1e308)", lambda: ephe.EPHEConfig(noa=2, sigma_floor=1e308), "sigma_floor"),
        ("ephe.tell(complex rewards)", lambda: ephe.tell(st, z, jnp.ones(4) * (1 + 1j), cfg), "rewards"),
        ("design_space(AR bounds 1e-9:1e9)",
         lambda: codesign.design_space(("aspect_ratio",), {"aspect_ratio": (1e-9, 1e9)}), "aspect_ratio"),
        ("ephe.tell(a NaN sample)", lambda: ephe.tell(st, z.at[0, 0].set(nan), jnp.ones(4), cfg), "z must be finite"),
    ]


# ---- well-formed edits of a results folder's files ----------------------------------------------
# Each edit leaves every file readable and plausible; none may change a result silently.  The run
# after it must either refuse in one line naming the file ("refused", with a fragment of that line),
# or give exactly the uninterrupted run's results, re-derived from verified checkpoints or continued
# from a consistent earlier state ("identical", with a fragment of the notice that says so, or None
# where the run continues as after a crash).


def tiny_settings(**changes):
    """The settings of :data:`TINY_SWEEP` (the same study from the Python API), with ``changes``."""
    from mubot_jax.study.sweep import SweepSettings

    base = dict(noa=(1,), stiffness=("H",), hm=("HM-4",), repeats=1, updates=3, rollouts=4, elite=2,
                duration=0.4, window=0.2, refine=False)
    return SweepSettings(**{**base, **changes})


#: the other study whose files the "copied from another folder" edits bring in (only C_d differs)
OTHER_CD = 0.5


def make_edit_folders(base: Path) -> dict:
    """The folders the edits start from: ``part`` (the tiny sweep stopped after 1 of 3 updates),
    ``full`` (the same sweep finished) and ``other`` (finished with C_d = :data:`OTHER_CD`)."""
    from mubot_jax.study.sweep import run_sweep

    base = Path(base)
    folders = {"part": base / "part", "full": base / "full", "other": base / "other"}
    run_sweep(tiny_settings(), folders["part"], progress=False, stop_after_updates=1, log=None)
    run_sweep(tiny_settings(), folders["full"], progress=False, log=None)
    run_sweep(tiny_settings(cd=OTHER_CD), folders["other"], progress=False, log=None)
    return folders


def rewrite_npz(path: Path, **changes) -> None:
    """Rewrite the ``.npz`` at ``path`` with each named array changed: a function of the old array,
    a new value, or None to drop it (a well-formed file, unlike a byte-level corruption)."""
    with np.load(path) as z:
        arrays = {k: z[k].copy() for k in z.files}
    for k, v in changes.items():
        if v is None:
            del arrays[k]
        else:
            arrays[k] = v(arrays[k]) if callable(v) else v
    path.unlink()
    np.savez(path, **arrays)


def _plus_tenth(a):
    a = a.copy()
    a.flat[0] += 0.1
    return a


def _raise_last_curve_entry(a):
    a = a.copy()
    a[-1] = a[-1] + 0.01
    return a


def _edit_json(path: Path, change) -> None:
    rec = json.loads(path.read_text())
    change(rec)
    path.write_text(json.dumps(rec, indent=2))


def _set_speed(rec):
    rec["summary"]["speed_cm_s"] = 99.0


def _edit_csv_speed(path: Path) -> None:
    import csv
    import io

    rows = list(csv.DictReader(io.StringIO(path.read_text())))
    col = next(c for c in rows[0] if c.startswith("final_speed_cm_s") or c == "speed_cm_s")
    rows[0][col] = "99.0"
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    path.write_text(buf.getvalue())


def _settings_cd(out: Path, cd: float) -> None:
    """settings.json with C_d changed and its hash recomputed, as a careful hand would."""
    from mubot_jax.study import engine

    rec = json.loads((out / "settings.json").read_text())
    rec["settings"]["cd"] = cd
    rec["hash"] = engine.settings_hash(rec["settings"])
    (out / "settings.json").write_text(json.dumps(rec, indent=2))


def _journal_ahead(out: Path) -> None:
    """The state a crash between a journal's write and its checkpoint's leaves: the journal names
    the next update's checkpoint and, as its predecessor, the one on disk."""
    import hashlib

    ck = out / "checkpoints" / "noa1.npz"
    journal = json.loads(ck.with_suffix(".json").read_text())
    with np.load(ck) as z:
        done = int(z["updates_done"])
    journal.update(updates_done=done + 1, sha256="0" * 64,
                   previous={"sha256": hashlib.sha256(ck.read_bytes()).hexdigest(), "updates_done": done})
    ck.with_suffix(".json").write_text(json.dumps(journal))


def _copy_from(src_key: str, *names):
    def edit(out, folders):
        for n in names:
            shutil.copy2(folders[src_key] / n, out / n)
    return edit


CK, JOURNAL, RECORD = "checkpoints/noa1.npz", "checkpoints/noa1.json", "cases/noa1_H_HM-4.json"

#: (what, start folder, edit(out, folders), run with C_d changed?, expected, fragment)
STATE_EDITS = [
    ("checkpoint: one search-mean entry +0.1 (folder finished)", "full",
     lambda out, f: rewrite_npz(out / CK, state_mean=_plus_tenth), False, "refused", "is not the one its journal"),
    ("checkpoint: one search-mean entry +0.1, finished.json deleted", "full",
     lambda out, f: (rewrite_npz(out / CK, state_mean=_plus_tenth), (out / "finished.json").unlink()), False,
     "refused", "is not the one its journal"),
    ("checkpoint of an interrupted run: one search-mean entry +0.1", "part",
     lambda out, f: rewrite_npz(out / CK, state_mean=_plus_tenth), False, "refused", "is not the one its journal"),
    ("checkpoint: the last learning-curve entry raised", "full",
     lambda out, f: (rewrite_npz(out / CK, curve_max_reward=_raise_last_curve_entry),
                     (out / "finished.json").unlink()), False, "refused", "is not the one its journal"),
    ("checkpoint rolled back two updates (its journal kept)", "full", _copy_from("part", CK), False,
     "refused", "is not the one its journal"),
    ("checkpoint and journal both rolled back two updates", "full", _copy_from("part", CK, JOURNAL), False,
     "identical", None),
    ("journal one update ahead of its checkpoint (a crash between their writes)", "part",
     lambda out, f: _journal_ahead(out), False, "identical", None),
    ("journal deleted", "full", lambda out, f: (out / JOURNAL).unlink(), False, "refused", "has no journal"),
    ("journal deleted and the checkpoint edited", "full",
     lambda out, f: ((out / JOURNAL).unlink(), rewrite_npz(out / CK, state_mean=_plus_tenth)), False,
     "refused", "has no journal"),
    ("journal deleted and the checkpoint edited, finished.json deleted", "full",
     lambda out, f: ((out / JOURNAL).unlink(), rewrite_npz(out / CK, state_mean=_plus_tenth),
                     (out / "finished.json").unlink()), False, "refused", "has no journal"),
    ("checkpoint and journal copied from a study of another C_d", "full", _copy_from("other", CK, JOURNAL), False,
     "refused", "was computed under other settings"),
    ("checkpoint and journal copied from a study of another C_d, finished.json deleted", "full",
     lambda out, f: (_copy_from("other", CK, JOURNAL)(out, f), (out / "finished.json").unlink()), False,
     "refused", "was computed under other settings"),
    ("settings.json: C_d changed with its hash; rerun with that C_d", "full",
     lambda out, f: _settings_cd(out, OTHER_CD), True, "refused", "was computed under other settings"),
    ("settings.json: C_d changed with its hash; rerun as before", "full",
     lambda out, f: _settings_cd(out, OTHER_CD), False, "refused", "was made with different settings"),
    ("case record: the speed set to 99 cm/s", "full", lambda out, f: _edit_json(out / RECORD, _set_speed), False,
     "identical", "changed after the sweep finished"),
    ("case record: the speed set to 99 cm/s, finished.json deleted", "full",
     lambda out, f: (_edit_json(out / RECORD, _set_speed), (out / "finished.json").unlink()), False,
     "identical", "no updates left to run"),
    ("case record deleted", "full", lambda out, f: (out / RECORD).unlink(), False,
     "identical", "changed after the sweep finished"),
    ("case record copied from a study of another C_d", "full", _copy_from("other", RECORD), False,
     "identical", "changed after the sweep finished"),
    ("a case record the sweep did not write added", "full",
     lambda out, f: shutil.copy2(out / RECORD, out / "cases" / "noa1_H_HM-3.json"), False,
     "refused", "is not a file this sweep wrote"),
    ("results.csv truncated", "full",
     lambda out, f: (out / "results.csv").write_bytes((out / "results.csv").read_bytes()[:40]), False,
     "identical", "changed after the sweep finished"),
    ("results.csv: one speed edited", "full", lambda out, f: _edit_csv_speed(out / "results.csv"), False,
     "identical", "changed after the sweep finished"),
    ("results.csv deleted", "full", lambda out, f: (out / "results.csv").unlink(), False,
     "identical", "no updates left to run"),
    ("finished.json: a file's digest edited", "full",
     lambda out, f: _edit_json(out / "finished.json", lambda r: r["files"].__setitem__("results.csv", "0" * 64)),
     False, "identical", "changed after the sweep finished"),
    ("finished.json deleted", "full", lambda out, f: (out / "finished.json").unlink(), False,
     "identical", "no updates left to run"),
]


def run_state_edit(case, folders: dict, scratch: Path) -> tuple:
    """Apply one :data:`STATE_EDITS` case to a copy of its start folder and rerun the sweep there:
    ``(outcome, line, ok)`` — outcome "refused", "identical" or "CHANGED" (results that differ from
    the uninterrupted run's: the edit was used), the refusal's or notice's line, and whether the
    outcome is the expected one."""
    import io

    from mubot_jax.study.sweep import run_sweep

    what, start, edit, other_cd, expected, fragment = case
    out = Path(scratch) / "edited"
    shutil.copytree(folders[start], out)
    edit(out, folders)
    log = io.StringIO()
    settings = tiny_settings(cd=OTHER_CD) if other_cd else tiny_settings()
    try:
        run_sweep(settings, out, progress=False, log=log)
    except ValueError as exc:  # DamagedFile, SettingsMismatch: the refusals the CLI prints as one line
        line = str(exc)
        ok = expected == "refused" and "\n" not in line and (fragment or "") in line
        return "refused", line, ok
    full = folders["full"]
    same = all((out / rel).read_bytes() == (full / rel).read_bytes() for rel in ("results.csv", RECORD))
    notice = [ln for ln in log.getvalue().splitlines() if fragment and fragment in ln]
    line = notice[0] if notice else (log.getvalue().strip().splitlines() or [""])[-1]
    ok = same and expected == "identical" and (fragment is None or bool(notice))
    return ("identical" if same else "CHANGED"), line, ok
