import numpy as np
import pytest

from learner.advantages import gate_gae, option_gae


def _episode_data(seed, t=40, b=5, tau=3):
    rng = np.random.default_rng(seed)
    rewards = rng.random((t, b)).round(1) * (rng.random((t, b)) < 0.3)
    terminated = rng.random((t, b)) < 0.06
    truncated = ~terminated & (rng.random((t, b)) < 0.03)
    decisions = np.zeros((t, b), bool)
    age = np.zeros(b, int)
    fresh = np.ones(b, bool)
    for i in range(t):
        decisions[i] = fresh | (age >= tau)
        age = np.where(decisions[i], 1, age + 1)
        fresh = terminated[i] | truncated[i]
    return rewards, terminated, truncated, decisions, rng


def _plain_gae(r, v, boot, term, trunc, gamma, lam):
    """Textbook GAE for one env, written as a loop over steps."""
    t_len = len(r)
    adv = np.zeros(t_len)
    last = 0.0
    for t in reversed(range(t_len)):
        if term[t]:
            nxt, last = 0.0, 0.0
        elif trunc[t]:
            nxt, last = v[t], 0.0
        else:
            nxt = boot if t == t_len - 1 else v[t + 1]
        delta = r[t] + gamma * nxt - v[t]
        last = delta + gamma * lam * last
        adv[t] = last
    return adv


@pytest.mark.parametrize("seed", range(5))
def test_option_gae_without_decisions_is_plain_gae(seed):
    r, term, trunc, _, rng = _episode_data(seed)
    v = rng.standard_normal(r.shape)
    boot = rng.standard_normal(r.shape[1])
    adv, ret = option_gae(r, term, trunc, np.zeros_like(term), v, v * 0, boot, 0.97, 0.9)
    for b in range(r.shape[1]):
        assert np.allclose(adv[:, b], _plain_gae(r[:, b], v[:, b], boot[b], term[:, b], trunc[:, b], 0.97, 0.9))
    assert np.allclose(ret, adv + v)


def _reference_option_gae(r, term, trunc, dec, vo, vg, boot, gamma, lam):
    """Per env: cut the chain at each decision and bootstrap with V_g there."""
    t_len, n_env = r.shape
    adv = np.zeros(r.shape)
    for b in range(n_env):
        last = 0.0
        for t in reversed(range(t_len)):
            if term[t, b]:
                nxt, last = 0.0, 0.0
            elif trunc[t, b]:
                nxt, last = vo[t, b], 0.0
            elif t == t_len - 1:
                nxt = boot[b]
            elif dec[t + 1, b]:
                nxt, last = vg[t + 1, b], 0.0
            else:
                nxt = vo[t + 1, b]
            last = r[t, b] + gamma * nxt - vo[t, b] + gamma * lam * last
            adv[t, b] = last
    return adv


def _reference_gate_gae(r, term, trunc, dec, vg, boot, gamma, lam):
    """Per env: list the segments, then GAE over them with discount γ^len."""
    t_len, n_env = r.shape
    adv = np.zeros(r.shape)
    for b in range(n_env):
        starts = [t for t in range(t_len) if dec[t, b]]
        segs = []
        for s in starts:
            ret, disc, t = 0.0, 1.0, s
            while True:
                ret += disc * r[t, b]
                disc *= gamma
                if term[t, b]:
                    segs.append((s, ret, disc, 0.0, True))
                    break
                if trunc[t, b]:
                    segs.append((s, ret, disc, vg[t, b], True))
                    break
                if t == t_len - 1:
                    segs.append((s, ret, disc, boot[b], True))
                    break
                if dec[t + 1, b]:
                    segs.append((s, ret, disc, vg[t + 1, b], False))
                    break
                t += 1
        last = 0.0
        for s, ret, disc, v_end, ends in reversed(segs):
            last = ret + disc * v_end - vg[s, b] + (0.0 if ends else lam * disc * last)
            adv[s, b] = last
    return adv


@pytest.mark.parametrize("seed", range(5))
def test_option_and_gate_gae_equal_reference_loops(seed):
    r, term, trunc, dec, rng = _episode_data(seed)
    vo, vg = rng.standard_normal(r.shape), rng.standard_normal(r.shape)
    boot = rng.standard_normal(r.shape[1])
    adv, _ = option_gae(r, term, trunc, dec, vo, vg, boot, 0.95, 0.8)
    assert np.allclose(adv, _reference_option_gae(r, term, trunc, dec, vo, vg, boot, 0.95, 0.8))
    gadv, gret = gate_gae(r, term, trunc, dec, vg, boot, 0.95, 0.8)
    assert np.allclose(gadv, _reference_gate_gae(r, term, trunc, dec, vg, boot, 0.95, 0.8))
    assert np.allclose(gret[dec], (gadv + vg)[dec]) and (gret[~dec] == 0).all()


def test_gate_gae_with_lambda_one_is_the_discounted_return_minus_value():
    # one env, one episode of 6 steps, decisions every 2 steps, reward at the end
    r = np.array([[0.0], [0], [0], [0], [0], [1.0]])
    term = np.array([[False]] * 5 + [[True]])
    dec = np.array([[True], [False], [True], [False], [True], [False]])
    vg = np.array([[0.3], [0], [0.5], [0], [0.7], [0]])
    adv, _ = gate_gae(r, term, np.zeros_like(term), dec, vg, np.zeros(1), 0.9, 1.0)
    assert adv[0, 0] == pytest.approx(0.9 ** 5 - 0.3)
    assert adv[2, 0] == pytest.approx(0.9 ** 3 - 0.5)
    assert adv[4, 0] == pytest.approx(0.9 - 0.7)
