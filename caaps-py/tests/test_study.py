"""The study of the ``caaps run`` command from Python."""

import json
import os
import re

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


def test_a_study_from_a_dict_returns_its_report(tmp_path, capfd):
    out = tmp_path / "study"
    report = caaps.run_study(tiny(out))
    # progress is off by default: nothing printed
    assert capfd.readouterr() == ("", "")
    with open(out / "report.json") as f:
        assert report == json.load(f)
    assert report["env"] == "Pendulum-v1"
    assert os.path.exists(out / "report.md")
    # finished stages are reused: the same report comes back
    again = caaps.run_study(tiny(out))
    assert again["caaps"] == report["caaps"]
    assert capfd.readouterr() == ("", "")


#: The lines of ``caaps run`` on the tiny study, in order (``{out}`` its
#: folder, ``S`` a time in seconds).
RUN_LINES = [
    r"\[policies\] 2 trained, 0 already there \(S s\) in {out}/policies",
    r"\[selector w=0\] trained with cem in S s: {out}/selectors/w0/selector.safetensors",
    r"\[selector w=2\] trained with cem in S s: {out}/selectors/w2/selector.safetensors",
    r"\[evaluate\] \[\] +test return .* FLOPs/step .* ns/step",
    r"\[evaluate\] \[64\] +test return .* FLOPs/step .* ns/step",
    r"\[evaluate\] CAAPS w=0 +test return .* selector\) .* ns/step  usage \[.*\]",
    r"\[evaluate\] CAAPS w=2 +test return .* selector\) .* ns/step  usage \[.*\]",
    r"\[evaluate\] done in S s: {out}/evaluation.json",
    r"\[report\] {out}/report.md",
    r"study tiny done in S s: {out}/report.md",
]


def test_progress_prints_the_commands_lines(tmp_path, capfd):
    out = tmp_path / "study"
    caaps.run_study(tiny(out), progress=True)
    printed, err = capfd.readouterr()
    # stderr: the trainers' progress (log lines off a terminal, PPO's
    # candidates training in parallel), as the command shows it
    assert all(line.startswith("[ppo Pendulum-v1 ") for line in err.splitlines()), err
    lines = printed.splitlines()
    assert len(lines) == len(RUN_LINES), printed
    for line, pattern in zip(lines, RUN_LINES):
        pattern = pattern.replace("{out}", re.escape(str(out))).replace("S s", r"\d+\.\d s")
        assert re.fullmatch(pattern, line), (line, pattern)
    # a second run reuses every stage, and says so
    caaps.run_study(tiny(out), progress=True)
    printed, err = capfd.readouterr()
    assert err == ""
    lines = [re.sub(r"\d+\.\d s", "S s", line) for line in printed.splitlines()]
    assert lines == [
        f"[policies] 0 trained, 2 already there (S s) in {out}/policies",
        f"[selector w=0] already trained: {out}/selectors/w0/selector.safetensors",
        f"[selector w=2] already trained: {out}/selectors/w2/selector.safetensors",
        f"[evaluate] already done: {out}/evaluation.json",
        f"[report] {out}/report.md",
        f"study tiny done in S s: {out}/report.md",
    ], printed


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
