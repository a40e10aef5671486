"""The installed package: its stubs, docstrings, and Gymnasium's module
syntax."""

import inspect
import os

import gymnasium as gym

import caaps


def test_the_stubs_and_marker_are_installed():
    folder = os.path.dirname(caaps.__file__)
    assert os.path.exists(os.path.join(folder, "_caaps.pyi"))
    assert os.path.exists(os.path.join(folder, "py.typed"))
    stub = open(os.path.join(folder, "_caaps.pyi")).read()
    for name in dir(caaps._caaps):
        if not name.startswith("_"):
            assert f"def {name}(" in stub or f"class {name}:" in stub, f"{name} is not in the stubs"


def test_every_public_item_has_a_docstring():
    missing = []
    for name in caaps.__all__:
        obj = getattr(caaps, name)
        if name.startswith("__"):
            continue
        if not (inspect.getdoc(obj) or "").strip():
            missing.append(name)
        if inspect.isclass(obj):
            for attr, value in vars(obj).items():
                if attr.startswith("_"):
                    continue
                if not (getattr(value, "__doc__", None) or "").strip():
                    missing.append(f"{name}.{attr}")
    assert not missing, missing


def test_gymnasium_imports_caaps_by_the_module_syntax():
    env = gym.make("caaps:caaps/MountainCar-v0")
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
