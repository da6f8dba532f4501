"""Results folders read back into Python (mubot_jax.study.results.load_study) and the software
record every folder carries (mubot_jax.provenance).  Reads committed folders: no simulation."""

import csv
import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import mubot_jax as mj
from mubot_jax import provenance
from mubot_jax.study.results import load_study, unit_of

DATA = Path(__file__).parent / "data"
SWEEP = DATA / "sweep_format1" / "finished"
EXPLORE = DATA / "explore_quick_flat_settings"


def test_a_sweep_folder_is_one_row_per_repeat_with_the_case_parameters():
    res = load_study(SWEEP, frame=False)
    assert res.kind == "sweep" and isinstance(res.table, dict)
    rows = list(csv.DictReader((SWEEP / "results.csv").open()))
    assert len(res) == len(rows)
    t = res.table
    assert all(v.shape == (len(rows),) for v in t.values())
    np.testing.assert_array_equal(t["speed_cm_s"], [float(r["speed_cm_s"]) for r in rows])
    assert list(t["stiffness_label"]) == [r["stiffness"] for r in rows] and "stiffness" not in t
    # the numeric stiffness, the coefficients and the cap come from the case records and settings
    for i, r in enumerate(rows):
        case = json.loads((SWEEP / "cases" / f"noa{r['noa']}_{r['stiffness']}_{r['hm']}.json").read_text())["case"]
        assert t["stiffness_k_hat_Nmm_per_rad"][i] == case["k_hat_nmm"] and t["ca"][i] == case["ca"]
        assert t["cp"][i] == case["cp"] and t["point"][i] == case["name"]
    assert set(t["amplitude_max_V"]) == {res.settings["amplitude_max"]}
    # exactly one best repeat per case, the fastest
    for name in set(t["point"]):
        sel = t["point"] == name
        assert t["best_repeat"][sel].sum() == 1
        assert t["speed_cm_s"][sel][t["best_repeat"][sel] == 1][0] == t["speed_cm_s"][sel].max()
    assert res.units["speed_cm_s"] == "cm/s" and res.units["frequency_Hz"] == "Hz"
    assert res.software is None  # a folder from before the record: said, not invented


def test_sweep_and_explore_tables_share_one_vocabulary():
    sweep, explore = load_study(SWEEP, frame=False), load_study(EXPLORE, frame=False)
    assert explore.kind == "explore" and explore.settings["grid"]
    explore_header = next(csv.reader((EXPLORE / "results.csv").open()))
    assert explore.columns == explore_header  # explore's table is its CSV
    parameters = explore_header[:explore_header.index("speed_cm_s")]
    assert [c for c in sweep.columns if c in parameters] == parameters  # same names, same order
    shared = set(sweep.columns) & set(explore.columns)
    assert {"speed_cm_s", "frequency_Hz", "wavelength_cm", "stiffness_k_hat_Nmm_per_rad", "best_repeat"} <= shared
    assert explore.table["speed_cm_s"].dtype == np.float64 and explore.table["point"].dtype == object


def test_units_are_read_from_the_column_names():
    assert unit_of("speed_cm_s") == "cm/s" and unit_of("speed_BL_s") == "body lengths/s"
    assert unit_of("phase_cycles_12") == "cycles" and unit_of("tail_torque_spring_uNm") == "µN·m"
    assert unit_of("stiffness_k_hat_Nmm_per_rad") == "N·mm/rad" and unit_of("joint_stiffness_Nm_per_rad") == "N·m/rad"
    assert unit_of("d_speed_d_cap_cm_s_per_V") == "cm/s per V" and unit_of("electrical_power_mW") == "mW"
    assert unit_of("strouhal") == unit_of("cost_of_transport") == unit_of("cd") == "1"
    assert unit_of("hm") == unit_of("repeat") == unit_of("active_bounds") == ""


def test_pareto_and_reproduce_folders(tmp_path):
    front = tmp_path / "front"
    front.mkdir()
    gait = {"amplitude_V": [1.0, 2.0], "phase_cycles": [0.0, 0.5], "frequency_Hz": 2.0}
    (front / "pareto.json").write_text(json.dumps({
        "noa": 2, "stiffness": "H", "hm": "HM-4", "seed": 0, "updates": 3, "weights": [0.0, 0.1],
        "speed_m_s": [0.05, 0.04], "electrical_power_W": [0.2, 0.1], "energy_per_metre_J_m": [4.0, 2.5],
        "cost_of_transport": [30.0, 20.0], "objective_m_s": [0.05, 0.03], "best_sampled_m_s": [0.051, 0.041],
        "front": [True, True], "cost": "cost_of_transport", "mass_kg": 0.01, "gaits": [gait, gait],
        "software": {"mubot_jax": "0.1.0"}}))
    res = load_study(front, frame=False)
    assert res.kind == "pareto" and res.settings["noa"] == 2 and res.software == {"mubot_jax": "0.1.0"}
    np.testing.assert_allclose(res.table["speed_cm_s"], [5.0, 4.0])  # the sweep's units, not m/s
    np.testing.assert_allclose(res.table["electrical_power_mW"], [200.0, 100.0])
    assert list(res.table["on_front"]) == [1, 1] and list(res.table["amplitude_V_2"]) == [2.0, 2.0]

    rep = tmp_path / "rep"
    rep.mkdir()
    card = {"line": "0 of 8 reproduced, 6 partly", "claims": {"C1": {"verdict": "partly"}, "C2": {"verdict": "not"}}}
    (rep / "reproduction.json").write_text(json.dumps({
        "default": {"label": "default model", "settings": {"pressure_planes": "trailing_edge"},
                    "fit": {"amplitude_max_V": 2.27}, "scorecard": card, "fastest": "noa6_L_HM-4", "fastest_cm_s": 17.1,
                    "slowest": "noa2_H_HM-1", "slowest_cm_s": 3.9,
                    "slowest_prediction": {"speed_cm_s": 4.05, "error": -0.0625}},
        "literal": {"label": "K = K̂", "settings": {}, "fit": {"amplitude_max_V": None}, "scorecard": None},
        "experiments": {"fin_spring_1": {}}, "software": {"mubot_jax": "0.1.0"}}))
    res = load_study(rep, frame=False)
    assert res.kind == "reproduce" and list(res.table["variant"]) == ["default", "literal"]
    assert res.table["fitted_amplitude_max_V"][0] == 2.27 and math.isnan(res.table["fitted_amplitude_max_V"][1])
    assert list(res.table["verdict_C2"]) == ["not", ""] and res.units["paper_slowest_case_error"] == "1"


def test_a_folder_that_is_none_is_refused_in_one_line(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_study(tmp_path / "missing")
    with pytest.raises(ValueError, match="is not a results folder"):
        load_study(tmp_path)
    unfinished = tmp_path / "unfinished"
    shutil.copytree(DATA / "sweep_format1" / "unfinished", unfinished)
    if not (unfinished / "results.csv").exists():
        with pytest.raises(ValueError, match="not finished"):
            load_study(unfinished)
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "pareto.json").write_text("{")
    with pytest.raises(ValueError, match="pareto.json") as info:
        load_study(tmp_path / "bad")
    assert "\n" not in str(info.value)


def test_a_dataframe_when_pandas_is_installed():
    pd = pytest.importorskip("pandas")
    res = load_study(SWEEP)
    assert isinstance(res.table, pd.DataFrame) and len(res.table) == len(load_study(SWEEP, frame=False))


def test_without_pandas_a_frame_asked_for_is_refused(monkeypatch):
    import builtins
    real = builtins.__import__

    def no_pandas(name, *a, **k):
        if name == "pandas":
            raise ImportError("no pandas")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_pandas)
    assert isinstance(load_study(SWEEP).table, dict)  # the default falls back to arrays
    with pytest.raises(ValueError, match="needs pandas"):
        load_study(SWEEP, frame=True)


def test_the_software_record_names_versions_and_the_checkout():
    rec = provenance.software()
    assert rec["mubot_jax"] == mj.__version__ and rec["python"].count(".") == 2
    assert rec["jax"] and rec["numpy"] == np.__version__
    root = Path(mj.__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    except OSError:
        head = ""
    if head and (root / ".git").exists():
        assert rec["commit"] == head and isinstance(rec["modified"], bool)
    line = provenance.software_line(rec)
    assert line.startswith(f"mubot-jax {mj.__version__}") and f"Python {rec['python']}" in line
    assert "not recorded" in provenance.software_line(None)
    assert provenance.commit(Path("/")) is None  # outside the package's checkout: no commit claimed
