"""Loading model files, acting one at a time and in batches, counters, and
the errors of bad input."""

import os
import shutil

import numpy as np
import pytest

import caaps
from conftest import CANDIDATES, SELECTOR_W2, numpy_forward


def test_load_policy_reports_its_shape():
    p = caaps.load_policy(CANDIDATES[2])
    assert (p.obs_dim, p.action_dim, p.hidden, p.head) == (3, 1, [64, 64], "gaussian")
    assert p.flops == 2 * (3 * 64 + 64 * 64 + 64 * 1)
    assert p.name == "[64,64]" and p.env_id == "Pendulum-v1"
    assert "Policy(" in repr(p)


def test_policy_act_matches_the_format_in_numpy(pendulum_obs):
    for path in CANDIDATES:
        p = caaps.load_policy(path)
        want = numpy_forward(path, pendulum_obs)
        got = p.act_batch(pendulum_obs)
        assert got.shape == (len(pendulum_obs), 1) and got.dtype == np.float64
        # float32 networks against a float64 reference
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4)


def test_single_and_batched_policy_acts_agree_exactly(pendulum_obs):
    p = caaps.load_policy(CANDIDATES[3])
    batch = p.act_batch(pendulum_obs)
    for r in range(0, len(pendulum_obs), 97):
        assert np.array_equal(p.act(pendulum_obs[r]), batch[r])


def test_load_selector_and_scores(pendulum_obs):
    s = caaps.load_selector(SELECTOR_W2)
    assert (s.obs_dim, s.num_candidates, s.hidden) == (3, 4, [16])
    assert s.flops == 2 * (3 * 16 + 16 * 4)
    np.testing.assert_allclose(s.scores(pendulum_obs[0]), numpy_forward(SELECTOR_W2, pendulum_obs[0]), rtol=1e-4, atol=1e-4)
    assert len(s.params()) == s.num_params


def test_meta_policy_single_and_batched_agree_exactly(pendulum_obs):
    sel = caaps.load_selector(SELECTOR_W2)
    one = caaps.MetaPolicy(sel, CANDIDATES)
    many = caaps.MetaPolicy(sel, [caaps.load_policy(c) for c in CANDIDATES])
    actions, cands = many.act_batch(pendulum_obs)
    assert actions.shape == (len(pendulum_obs), 1) and cands.shape == (len(pendulum_obs),)
    for r, o in enumerate(pendulum_obs):
        a, k = one.act(o)
        assert k == cands[r]
        assert np.array_equal(a, actions[r])
    # several candidates are used on these states, so the grouping is exercised
    assert len(set(cands.tolist())) >= 2
    assert one.usage == many.usage and one.flops_total == many.flops_total
    assert one.steps == len(pendulum_obs) and many.calls == 1


def test_meta_policy_is_the_argmax_of_the_selector(pendulum_obs):
    sel = caaps.load_selector(SELECTOR_W2)
    meta = caaps.MetaPolicy(sel, CANDIDATES)
    for o in pendulum_obs[:200]:
        a, k = meta.act(o)
        assert k == int(np.argmax(sel.scores(o)))
        assert np.array_equal(a, caaps.load_policy(CANDIDATES[k]).act(o))


def test_counters_count_flops_and_usage(pendulum_obs):
    meta = caaps.MetaPolicy(caaps.load_selector(SELECTOR_W2), CANDIDATES)
    total = 0
    for o in pendulum_obs[:50]:
        _, k = meta.act(o)
        assert meta.last_flops == meta.candidate_flops[k] + meta.selector_flops
        total += meta.last_flops
    assert meta.flops_total == total and sum(meta.usage) == 50 == meta.steps
    assert meta.flops_per_step == pytest.approx(total / 50)
    meta.act_batch(pendulum_obs[:10])
    assert meta.calls == 51 and meta.steps == 60
    meta.reset_counters()
    assert (meta.calls, meta.steps, meta.flops_total, meta.usage) == (0, 0, 0, [0, 0, 0, 0])
    assert meta.costs[-1] == 1.0 and meta.candidate_names[0] == "[]"


def test_min_dwell_holds_the_choice_and_skips_the_selector(pendulum_obs):
    meta = caaps.MetaPolicy(caaps.load_selector(SELECTOR_W2), CANDIDATES, min_dwell=3)
    ks = []
    for o in pendulum_obs[:9]:
        _, k = meta.act(o)
        ks.append(k)
    assert ks[0] == ks[1] == ks[2] and ks[3] == ks[4] == ks[5]
    # the selector ran on steps 0, 3, 6 only
    assert meta.selector_flops_total == 3 * meta.selector_flops
    # each batch row is a lane with its own dwell: the same as three singles
    batch = caaps.MetaPolicy(caaps.load_selector(SELECTOR_W2), CANDIDATES, min_dwell=3)
    rows = pendulum_obs[:4]
    single = [caaps.MetaPolicy(caaps.load_selector(SELECTOR_W2), CANDIDATES, min_dwell=3) for _ in rows]
    for step in range(5):
        obs = rows + 0.1 * step
        _, cands = batch.act_batch(obs)
        assert cands.tolist() == [m.act(o)[1] for m, o in zip(single, obs)]


def test_softmax_is_seeded():
    sel = caaps.load_selector(SELECTOR_W2)
    obs = np.array([1.0, 0.0, 0.0])
    runs = []
    for _ in range(2):
        m = caaps.MetaPolicy(sel, CANDIDATES, mode="softmax", temperature=50.0, seed=3)
        runs.append([m.act(obs)[1] for _ in range(100)])
    assert runs[0] == runs[1]
    assert len(set(runs[0])) > 1  # a high temperature spreads the choices


def test_discrete_policies_act_with_ints(tmp_path):
    torch = pytest.importorskip("torch")
    net = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.Tanh(), torch.nn.Linear(8, 2))
    path = tmp_path / "cartpole.safetensors"
    caaps.from_torch(net, str(path), head="categorical")
    p = caaps.load_policy(str(path))
    a = p.act(np.zeros(4))
    assert isinstance(a, int)
    assert p.act_batch(np.zeros((3, 4))).dtype == np.int64


@pytest.mark.parametrize(
    "obs, message",
    [
        (np.zeros(2), r"obs must have shape \(3,\), got \(2,\)"),
        (np.zeros((2, 3)), r"obs must have shape \(3,\), got \(2, 3\)"),
        (np.array([0.0, np.nan, 1.0]), r"obs\[1\] is NaN: observations must be finite"),
        (np.array([0.0, 1.0, np.inf]), r"obs\[2\] is inf: observations must be finite"),
        ("abc", r"obs: not an array of numbers"),
    ],
)
def test_bad_observations_raise_value_error(obs, message):
    meta = caaps.MetaPolicy(caaps.load_selector(SELECTOR_W2), CANDIDATES)
    with pytest.raises(ValueError, match=message):
        meta.act(obs)
    with pytest.raises(ValueError, match=message):
        caaps.load_policy(CANDIDATES[0]).act(obs)
    assert meta.steps == 0


@pytest.mark.parametrize(
    "obs, message",
    [
        (np.zeros(3), r"obs must have shape \(n, 3\), got \(3,\)"),
        (np.zeros((4, 2)), r"obs must have shape \(n, 3\), got \(4, 2\)"),
        (np.array([[0.0, 1.0, 2.0], [0.0, 1.0, np.nan]]), r"obs\[1, 2\] is NaN"),
    ],
)
def test_bad_batches_raise_value_error(obs, message):
    meta = caaps.MetaPolicy(caaps.load_selector(SELECTOR_W2), CANDIDATES)
    with pytest.raises(ValueError, match=message):
        meta.act_batch(obs)


def test_other_array_types_are_read():
    meta = caaps.MetaPolicy(caaps.load_selector(SELECTOR_W2), CANDIDATES)
    o = np.array([0.3, -0.2, 1.5])
    a64, k64 = meta.act(o)
    a32, k32 = meta.act(o.astype(np.float32).astype(np.float64))
    al, kl = meta.act([float(v) for v in o.astype(np.float32)])
    assert k32 == kl and np.array_equal(a32, al)
    strided = np.zeros((3, 2))
    strided[:, 0] = o
    assert np.array_equal(meta.act(strided[:, 0])[0], a64)  # a non-contiguous view


def test_meta_policy_refuses_mismatched_parts():
    sel = caaps.load_selector(SELECTOR_W2)
    with pytest.raises(ValueError, match="selector candidates for the policy set: expected 3, got 4"):
        caaps.MetaPolicy(sel, CANDIDATES[:3])
    with pytest.raises(ValueError, match="at least one policy"):
        caaps.MetaPolicy(sel, [])
    with pytest.raises(ValueError, match=r"candidates\[1\]: expected a caaps.Policy or a model file's path, got int"):
        caaps.MetaPolicy(sel, [CANDIDATES[0], 5])
    with pytest.raises(ValueError, match='unknown mode "greedy"'):
        caaps.MetaPolicy(sel, CANDIDATES, mode="greedy")
    with pytest.raises(ValueError, match="temperature must be positive"):
        caaps.MetaPolicy(sel, CANDIDATES, mode="softmax", temperature=0.0)
    with pytest.raises(ValueError, match="min_dwell must be at least 1"):
        caaps.MetaPolicy(sel, CANDIDATES, min_dwell=0)
    with pytest.raises(ValueError, match='unknown cost model "log"'):
        caaps.MetaPolicy(sel, CANDIDATES, cost="log")
    m = caaps.MetaPolicy(sel, CANDIDATES, cost=[1.0, 2.0, 3.0, 4.0])
    assert m.costs == [0.25, 0.5, 0.75, 1.0]


def test_bad_files_raise(tmp_path):
    with pytest.raises(FileNotFoundError, match="no-such.safetensors"):
        caaps.load_policy(str(tmp_path / "no-such.safetensors"))
    with pytest.raises(ValueError, match="selector"):
        caaps.load_policy(SELECTOR_W2)  # a selector is not a policy
    with pytest.raises(ValueError, match="policy"):
        caaps.load_selector(CANDIDATES[0])
    torn = tmp_path / "torn.safetensors"
    with open(CANDIDATES[2], "rb") as f:
        torn.write_bytes(f.read()[:500])
    with pytest.raises(ValueError, match="torn.safetensors"):
        caaps.load_policy(str(torn))
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a model file at all")
    with pytest.raises(ValueError, match="junk.safetensors"):
        caaps.load_policy(str(junk))


def test_a_saved_selector_loads_back(tmp_path):
    sel = caaps.load_selector(SELECTOR_W2)
    path = tmp_path / "copy" / "sel.safetensors"
    sel.save(str(path))
    back = caaps.load_selector(str(path))
    assert np.array_equal(back.params(), sel.params())
