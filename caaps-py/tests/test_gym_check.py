"""``scripts/gym-check.py``, the replay of a study in Gymnasium's own
environments, on a small Pendulum study: it agrees with an honest report,
and finds a wrong number or a broken file."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import caaps

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "gym-check.py"


def config(out):
    return {
        "name": "gym_check",
        "env": "Pendulum-v1",
        "out_dir": str(out),
        "policies": {
            "shapes": [[], [64]],
            "trainer": {"kind": "ppo", "frames_per_update": 1000, "updates": 20, "n_minibatches": 4},
        },
        "trainer": {"kind": "cem", "samples": 16, "elites": 4, "epochs": 2},
        "objective": {"w": [0.0, 2.0], "rollouts_per_sample": 2},
        "evaluation": {"validation_episodes": 4, "test_episodes": 30, "timing_steps": 400},
    }


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("gym_check") / "study"
    caaps.run_study(config(out))
    return out


def gym_check(folder, tmp_path, *args):
    """Runs the script on ``folder`` (40 fresh episodes per row); returns the
    finished process and the comparison it wrote as JSON."""
    js = tmp_path / "check.json"
    p = subprocess.run(
        [sys.executable, str(SCRIPT), str(folder), "--episodes", "40", "--json", str(js), *args],
        capture_output=True,
        text=True,
    )
    return p, (json.loads(js.read_text()) if js.exists() else None)


def rows(check):
    (run,) = check["runs"]
    return {r["name"]: r for r in run["rows"]}


def test_an_honest_report_agrees_with_its_replay(study, tmp_path):
    p, check = gym_check(study, tmp_path)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "all rows agree" in p.stdout
    report = json.loads((study / "report.json").read_text())
    got = rows(check)
    assert sorted(got) == ["CAAPS w=0", "CAAPS w=2", "[64]", "[]"]
    for b in report["baselines"]:
        r = got[b["name"]]
        assert r["verdict"] == "agree" and r["gym"]["n"] == 40
        # the script reads the files itself: the FLOPs come from the weights
        assert r["flops"] == b["flops"]
        assert r["report"]["mean"] == pytest.approx(b["return_mean"])
    for c in report["caaps"]:
        r = got[f"CAAPS w={c['w']:g}"]
        assert r["verdict"] == "agree"
        assert sum(r["usage_gym"]) == pytest.approx(1.0)
        assert len(r["usage_gym"]) == len(c["usage"]) == 2


def test_a_wrong_number_in_the_report_is_found(study, tmp_path):
    bad = tmp_path / "study"
    shutil.copytree(study, bad)
    report = json.loads((bad / "report.json").read_text())
    b = next(b for b in report["baselines"] if b["name"] == "[64]")
    b["return_mean"] += 500.0  # a Pendulum return is -2000 to 0; the intervals are ~100
    (bad / "report.json").write_text(json.dumps(report))
    p, check = gym_check(bad, tmp_path)
    assert p.returncode == 1, p.stdout + p.stderr
    got = rows(check)
    assert got["[64]"]["verdict"] == "DISAGREE"
    assert abs(got["[64]"]["diff"]) > got["[64]"]["tolerance"]
    # the other rows still agree: the check is per row
    assert [n for n, r in got.items() if r["verdict"] != "agree"] == ["[64]"]
    assert not check["all_agree"]


def test_a_broken_selector_file_is_named(study, tmp_path):
    bad = tmp_path / "study"
    shutil.copytree(study, bad)
    sel = bad / "selectors" / "w2" / "selector.safetensors"
    sel.write_bytes(sel.read_bytes()[:100])
    p, _ = gym_check(bad, tmp_path)
    assert p.returncode == 2, p.stdout + p.stderr
    assert str(sel) in p.stderr and "safetensors" in p.stderr, p.stderr
