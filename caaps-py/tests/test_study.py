"""The study of the ``caaps run`` command from Python."""

import json
import os

import pytest

import caaps


def tiny(out):
    return {
        "name": "tiny",
        "env": "Pendulum-v1",
        "out_dir": str(out),
        "policies": {
            "shapes": [[], [64]],
            "trainer": {"kind": "ppo", "frames_per_update": 1000, "updates": 2, "n_minibatches": 4},
        },
        "trainer": {"kind": "cem", "samples": 16, "elites": 4, "epochs": 2},
        "objective": {"w": [0.0, 2.0], "rollouts_per_sample": 2},
        "evaluation": {"validation_episodes": 4, "test_episodes": 4, "timing_steps": 400},
    }


TOML = """
name = "tiny"
env = "Pendulum-v1"
[policies]
shapes = [[], [64]]
[policies.trainer]
kind = "ppo"
frames_per_update = 1000
updates = 2
n_minibatches = 4
[trainer]
kind = "cem"
samples = 16
elites = 4
epochs = 2
[objective]
w = [0.0, 2.0]
rollouts_per_sample = 2
[evaluation]
validation_episodes = 4
test_episodes = 4
timing_steps = 400
"""


def test_a_study_from_a_dict_returns_its_report(tmp_path):
    out = tmp_path / "study"
    report = caaps.run_study(tiny(out))
    with open(out / "report.json") as f:
        assert report == json.load(f)
    assert report["env"] == "Pendulum-v1"
    assert os.path.exists(out / "report.md")
    # finished stages are reused: the same report comes back
    again = caaps.run_study(tiny(out))
    assert again["caaps"] == report["caaps"]


def test_a_study_from_a_toml_file(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TOML)
    report = caaps.run_study(str(path), out_dir=tmp_path / "from-file")
    assert os.path.exists(tmp_path / "from-file" / "report.json")
    assert report["env"] == "Pendulum-v1"


def test_bad_configs_raise_value_error_naming_the_field(tmp_path):
    cfg = tiny(tmp_path / "bad")
    cfg["objective"]["roll_outs"] = 3
    with pytest.raises(ValueError, match="roll_outs"):
        caaps.run_study(cfg)
    cfg = tiny(tmp_path / "bad")
    cfg["trainer"]["elites"] = 40
    with pytest.raises(ValueError, match="elites"):
        caaps.run_study(cfg)
    cfg = tiny(tmp_path / "bad")
    cfg["objective"]["w"] = []
    with pytest.raises(ValueError, match="objective.w"):
        caaps.run_study(cfg)
    path = tmp_path / "bad.toml"
    path.write_text(TOML.replace("samples = 16", "samples = sixteen"))
    with pytest.raises(ValueError, match="bad.toml"):
        caaps.run_study(str(path))
    with pytest.raises(FileNotFoundError):
        caaps.run_study(str(tmp_path / "missing.toml"))
