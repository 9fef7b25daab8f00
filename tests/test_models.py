import numpy as np
import pytest
import torch

from learner.trust_region import assign, flat, slices_of
from nets.policy import build_model
from protocol import decode, encode
from protocol.models import load_weights, policy_spec, to_weights

SHAPES = {"coords": (4,), "onehot": (2, 16, 16), "rgb": (16, 16, 3)}
# (obs, encoder): every pairing a spec may name; None is the obs' default
KINDS = [("coords", None), ("onehot", None), ("onehot", "mlp"), ("onehot", "cnn"), ("rgb", None), ("rgb", "cnn")]


def _obs(kind, n=6, seed=0):
    rng = np.random.default_rng(seed)
    if kind == "coords":
        return rng.integers(0, 16, (n, 4))
    return rng.integers(0, 2 if kind == "onehot" else 256, (n, *SHAPES[kind])).astype(np.uint8)


@pytest.mark.parametrize("kind,encoder", KINDS)
def test_shapes_and_distributions(kind, encoder):
    m = build_model(policy_spec(kind, SHAPES[kind], 16, options=3, encoder=encoder))
    x = m.preprocess(_obs(kind))
    assert m.gate_logp(x).shape == (6, 3) and m.option_logp(x).shape == (6, 3, 4) and m.value(x).shape == (6, 4)
    assert torch.allclose(m.gate_logp(x).exp().sum(-1), torch.ones(6))
    assert torch.allclose(m.option_logp(x).exp().sum(-1), torch.ones(6, 3))


@pytest.mark.parametrize("kind,encoder", KINDS)
def test_one_member_equals_its_column_of_the_ensemble(kind, encoder):
    torch.manual_seed(0)
    m = build_model(policy_spec(kind, SHAPES[kind], 16, options=3, encoder=encoder))
    with torch.no_grad():
        for p in m.parameters():
            p.add_(torch.randn_like(p) * 0.3)  # make the members differ
    x = m.preprocess(_obs(kind))
    full = m.option_logp(x)
    for o in range(3):
        assert torch.allclose(m.option_logp(x, o), full[:, o], atol=1e-5)
    assert not torch.allclose(full[:, 0], full[:, 1])


@pytest.mark.parametrize("kind,encoder", KINDS[1:])
def test_member_parameters_move_only_that_option(kind, encoder):
    torch.manual_seed(1)
    m = build_model(policy_spec(kind, SHAPES[kind], 16, options=3, encoder=encoder))
    x = m.preprocess(_obs(kind))
    before = m.option_logp(x).detach()
    slices = slices_of(m.options.member_parameters(1))
    assign(slices, flat(slices).detach() + 0.5)
    after = m.option_logp(x).detach()
    assert torch.equal(after[:, 0], before[:, 0]) and torch.equal(after[:, 2], before[:, 2])
    assert not torch.allclose(after[:, 1], before[:, 1])
    n_member = sum(p[i].numel() for p, i in m.options.member_parameters(1))
    assert n_member * 3 == sum(p.numel() for p in m.options.parameters())


def test_weights_travel_through_the_codec():
    m = build_model(policy_spec("onehot", SHAPES["onehot"], 16, options=4))
    frame = encode(to_weights(m, m.spec, version=5))
    w = decode(frame)
    assert w.version == 5 and w.model.params["options"] == 4
    other = build_model(w.model)
    load_weights(other, w)
    x = m.preprocess(_obs("onehot"))
    assert torch.equal(other.option_logp(x), m.option_logp(x))


def test_specs_name_the_default_encoder_and_old_specs_build_what_they_were_built_with():
    from protocol import ModelSpec

    for obs, want in [("coords", "mlp"), ("onehot", "keypoints"), ("rgb", "keypoints")]:
        spec = policy_spec(obs, SHAPES[obs], 16, options=2)
        assert spec.params["encoder"] == want and build_model(spec).encoder == want
        old = {k: v for k, v in spec.params.items() if k != "encoder"}  # written before specs named it
        assert build_model(ModelSpec(arch="hierarchical", params=old)).encoder == ("cnn" if obs == "rgb" else "mlp")


def test_weights_that_do_not_fit_are_refused():
    m = build_model(policy_spec("onehot", SHAPES["onehot"], 16, options=4, encoder="mlp"))
    small = build_model(policy_spec("onehot", SHAPES["onehot"], 16, options=2, encoder="mlp"))
    with pytest.raises(ValueError, match="shape"):
        load_weights(small, to_weights(m, m.spec, 1))
    m = build_model(policy_spec("onehot", SHAPES["onehot"], 16, options=4))  # keypoints: one encoder per option
    small = build_model(policy_spec("onehot", SHAPES["onehot"], 16, options=2))
    with pytest.raises(ValueError, match=r"unexpected \['options\.keypoints\.2"):
        load_weights(small, to_weights(m, m.spec, 1))
    with pytest.raises(ValueError, match="arch"):
        from protocol import ModelSpec
        build_model(ModelSpec(arch="transformer", params={}))


def test_onehot_cnn_reads_the_planes_as_an_image_and_bad_pairings_are_refused():
    m = build_model(policy_spec("onehot", SHAPES["onehot"], 16, options=2, encoder="cnn"))
    assert m.gate.conv1.in_channels == 2 and m.options.conv1.in_channels == 2 * 2
    assert build_model(policy_spec("onehot", SHAPES["onehot"], 16)).gate.conv is False
    for obs, enc in [("coords", "cnn"), ("coords", "keypoints"), ("rgb", "mlp"), ("onehot", "transformer")]:
        with pytest.raises(ValueError, match="encoder"):
            build_model(policy_spec(obs, SHAPES[obs], 16, encoder=enc))


def test_onehot_keypoints_find_the_agent_and_the_goal():
    m = build_model(policy_spec("onehot", SHAPES["onehot"], 16, options=2, encoder="keypoints"))
    planes = np.zeros((1, 2, 16, 16), np.uint8)
    planes[0, 0, 3, 12] = 1  # agent at row 3, column 12
    planes[0, 1, 15, 0] = 1  # goal at row 15, column 0
    x = m.preprocess(planes)
    assert x.shape == (1, 32, 2)
    enc = m.options.keypoints[1]
    with torch.no_grad():
        enc.detect.weight.zero_()
        enc.detect.weight[0, 0] = enc.detect.weight[1, 1] = 1.0  # detector 0 reads the agent plane, 1 the goal
        enc.log_scale.fill_(4.0)
    xy = enc(x)[0]  # x of every detector, then y
    grid = np.linspace(-1, 1, 16)
    assert xy[[0, 1, 4, 5]].tolist() == pytest.approx([grid[12], grid[0], grid[3], grid[15]], abs=1e-3)


def _one_hot_planes(n=16, b=300, seed=0):
    rng = np.random.default_rng(seed)
    planes = np.zeros((b, 2, n, n), np.uint8)
    for i, (ra, ca, rg, cg) in enumerate(rng.integers(0, n, (b, 4))):
        planes[i, 0, ra, ca] = planes[i, 1, rg, cg] = 1
    return planes


def test_onehot_keypoints_by_coordinate_pairs_match_the_direct_path_in_value_and_gradient():
    m = build_model(policy_spec("onehot", SHAPES["onehot"], 16, options=3, encoder="keypoints", eigen_inputs=2))
    m.set_phi_inputs(np.random.default_rng(1).normal(size=(256, 2)))
    torch.manual_seed(0)
    with torch.no_grad():  # detectors that tell the planes apart, as trained ones do
        for p in m.parameters():
            p.add_(0.5 * torch.randn_like(p))
    x = m.preprocess(_one_hot_planes(b=300))  # more rows than the 256 pairs of a 16×16 grid
    cells, pairs = m._layout(x)
    assert pairs is not None and pairs.shape == (300, 2)
    assert m._layout(x[:256])[1] is None  # a batch no larger than the pairs' table takes the direct path
    m.calibrate(x)
    results = []
    for m.keypoint_pairs in (True, False):  # the pairs path, then the direct one
        assert (m._layout(x)[1] is None) != m.keypoint_pairs
        out = m.option_logp(x)
        grads = torch.autograd.grad(out[:, 1].sum() + m.gate_logp(x)[:, 0].sum(), list(m.parameters()),
                                    allow_unused=True)
        results.append((out.detach(), [g for g in grads if g is not None]))
    (fast, fast_grads), (slow, slow_grads) = results
    assert torch.allclose(fast, slow, atol=1e-6)
    assert len(fast_grads) == len(slow_grads) > 0
    for a, b in zip(fast_grads, slow_grads):
        assert torch.allclose(a, b, atol=1e-5, rtol=1e-4)


def test_profiles_that_are_not_two_one_hot_planes_take_the_direct_path():
    m = build_model(policy_spec("onehot", SHAPES["onehot"], 16, options=2, encoder="keypoints"))
    planes = _one_hot_planes()
    assert m._layout(m.preprocess(planes))[1] is not None
    two_agents = planes.copy()
    two_agents[0, 0, 0, 0] = two_agents[0, 0, 0, 1] = 1
    half = m.preprocess(planes) * torch.tensor([1.0, 0.5])  # a goal plane of 0.5: sums to 0.5, not 1
    for x in (m.preprocess(two_agents), half, m.preprocess(_obs("onehot", n=300))):
        assert m._layout(x)[1] is None
        assert torch.isfinite(m.option_logp(x)).all()
    rgb = build_model(policy_spec("rgb", SHAPES["rgb"], 16, options=2, encoder="keypoints"))
    with pytest.raises(ValueError, match="one-hot planes"):
        rgb.options.keypoints[0](rgb.preprocess(_obs("rgb")), torch.zeros(6, 2, dtype=torch.long))


def test_keypoints_centres_are_set_by_the_first_batch_and_travel_with_the_weights():
    m = build_model(policy_spec("rgb", SHAPES["rgb"], 16, options=2, encoder="keypoints"))
    x, later = m.preprocess(_obs("rgb", seed=0)), m.preprocess(_obs("rgb", seed=1))
    m.calibrate(x)
    first = m.options.keypoints[0].mean.clone()
    m.calibrate(later)
    for enc in [*m.gate.keypoints, *m.options.keypoints, *m.values.keypoints]:
        assert torch.allclose(enc.centre, x.mean(0)) and enc.calibrated.item() == 1.0
    assert not torch.equal(m.options.keypoints[0].mean, first)  # the positions' statistics move per update
    other = build_model(m.spec)
    load_weights(other, decode(encode(to_weights(m, m.spec, version=1))))
    assert torch.equal(other.option_logp(later), m.option_logp(later))
