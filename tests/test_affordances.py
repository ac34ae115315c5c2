"""Affordances psi_ho: features, density vs torch.distributions, prior, and the MAP update."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from torch.distributions import LogNormal, Normal, VonMises

from ilcrf_pyro.affordances import (
    BACKGROUND_VOLUME,
    DENSITIES,
    DISTANCE_EPS,
    FIELDS,
    KAPPA_MAX,
    LOG_BACKGROUND,
    SIGMA_MIN,
    TABLE_CHUNK_ELEMENTS,
    AffordanceParams,
    AffordancePrior,
    RelativeFeatures,
    affordance_log_density,
    log_psi_mass,
    log_psi_table,
    map_update,
    map_update_batched,
    pairwise_features,
    posterior_draw,
    relative_features,
    wrap_angles,
)

PI = math.pi
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def tensor(*values, dtype=torch.float64):
    return torch.tensor(values, dtype=dtype)


def features_at(position, obj_yaw=0.0, reference=(0.0, 0.0, 1.0), human_yaw=0.0):
    return relative_features(tensor(*position), tensor(obj_yaw), tensor(*reference),
                             tensor(human_yaw))


def random_params(num_types: int, generator: torch.Generator,
                  dtype=torch.float64) -> AffordanceParams:
    def uniform(low, high):
        return low + (high - low) * torch.rand(num_types, generator=generator, dtype=dtype)

    return AffordanceParams.from_constrained(
        mu_d=uniform(-1.0, 1.0), sigma_d=uniform(0.1, 1.0), mu_r=uniform(-PI, PI),
        kappa_r=uniform(0.1, 20.0), mu_o=uniform(-PI, PI), kappa_o=uniform(0.1, 20.0),
        mu_v=uniform(-1.0, 1.0), sigma_v=uniform(0.05, 1.0))


def random_features(shape, generator: torch.Generator, dtype=torch.float64) -> RelativeFeatures:
    def uniform(low, high):
        return low + (high - low) * torch.rand(shape, generator=generator, dtype=dtype)

    return RelativeFeatures(uniform(0.05, 4.0), uniform(-PI, PI), uniform(-PI, PI),
                            uniform(-1.5, 1.5))


def reference_log_density(features: RelativeFeatures, params: AffordanceParams,
                          density: str = "location") -> torch.Tensor:
    """The same sum through torch.distributions, features (...,) -> (..., M); the density
    over location divides by the Jacobian d."""
    d, r, o, v = (t.unsqueeze(-1) for t in features)
    p = params
    features_form = (LogNormal(p.mu_d, p.sigma_d).log_prob(d)
                     + VonMises(p.mu_r, p.kappa_r).log_prob(r)
                     + VonMises(p.mu_o, p.kappa_o).log_prob(o)
                     + Normal(p.mu_v, p.sigma_v).log_prob(v))
    return features_form - d.log() if density == "location" else features_form


# --------------------------------------------------------------------------- features


def test_object_straight_ahead_at_one_metre():
    f = features_at((1.0, 0.0, 1.0), obj_yaw=0.5)
    assert f.d.item() == pytest.approx(1.0)
    assert f.r.item() == 0.0
    assert f.o.item() == pytest.approx(0.5)
    assert f.v.item() == 0.0


@pytest.mark.parametrize(("position", "bearing"), [
    ((0.0, 2.0, 1.0), PI / 2),      # to the left of a human facing +x
    ((0.0, -2.0, 1.0), -PI / 2),    # to the right
    ((1.0, 1.0, 1.0), PI / 4),
    ((-3.0, 0.0, 1.0), -PI),        # behind: pi wraps to -pi
])
def test_bearing_is_positive_to_the_left(position, bearing):
    f = features_at(position)
    assert f.r.item() == pytest.approx(bearing)
    assert f.d.item() == pytest.approx(math.hypot(*position[:2]))


def test_bearing_turns_with_the_human():
    # Facing +y: +y is straight ahead, -x is to the left, +x to the right.
    assert features_at((0.0, 2.0, 1.0), human_yaw=PI / 2).r.item() == pytest.approx(0.0)
    assert features_at((-1.0, 0.0, 1.0), human_yaw=PI / 2).r.item() == pytest.approx(PI / 2)
    assert features_at((1.0, 0.0, 1.0), human_yaw=PI / 2).r.item() == pytest.approx(-PI / 2)


def test_distance_is_3d_and_height_signed():
    f = features_at((3.0, 0.0, -3.0), reference=(0.0, 0.0, 1.0))
    assert f.d.item() == pytest.approx(5.0)
    assert f.v.item() == pytest.approx(-4.0)


def test_orientation_is_wrapped_difference():
    f = features_at((1.0, 0.0, 1.0), obj_yaw=3.0, human_yaw=-3.0)
    assert f.o.item() == pytest.approx(6.0 - 2.0 * PI)


def test_object_at_the_joint_is_finite():
    f = features_at((0.0, 0.0, 1.0))
    assert f.d.item() == DISTANCE_EPS
    assert f.r.item() == 0.0
    assert f.d.log().isfinite()


def test_object_directly_above_the_joint_has_zero_bearing():
    f = features_at((0.0, 0.0, 2.0), human_yaw=1.0)
    assert (f.d.item(), f.r.item(), f.v.item()) == (1.0, 0.0, 1.0)


def test_wrap_angles_range_and_exact_in_range():
    x = torch.linspace(-20.0, 20.0, 4001, dtype=torch.float64)
    w = wrap_angles(x)
    assert bool((w >= -PI).all() & (w < PI).all())
    assert torch.allclose(torch.cos(w), torch.cos(x)) and torch.allclose(torch.sin(w), torch.sin(x))
    assert wrap_angles(tensor(PI)).item() == -PI
    inside = torch.tensor([0.1, -PI, 3.0], dtype=torch.float32)
    assert torch.equal(wrap_angles(inside), inside)
    f32 = wrap_angles(torch.tensor([PI, -PI - 1e-7, 7 * PI], dtype=torch.float32))
    assert bool((f32 >= -PI).all() & (f32 < torch.tensor(PI, dtype=torch.float32)).all())


@given(angle=st.floats(-10.0, 10.0), shift=st.tuples(*[st.floats(-5.0, 5.0)] * 3),
       yaw=st.floats(-PI, PI), obj_yaw=st.floats(-PI, PI),
       obj=st.tuples(*[st.floats(-3.0, 3.0)] * 3))
@settings(max_examples=50, deadline=None)
def test_features_are_invariant_to_rotating_and_moving_the_scene(angle, shift, yaw, obj_yaw, obj):
    ref = torch.tensor([0.3, -0.2, 1.1], dtype=torch.float64)
    pos = torch.tensor(obj, dtype=torch.float64)
    c, s = math.cos(angle), math.sin(angle)
    rot = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    move = torch.tensor(shift, dtype=torch.float64)
    before = relative_features(pos, tensor(obj_yaw), ref, tensor(yaw))
    after = relative_features(rot @ pos + move, tensor(obj_yaw + angle), rot @ ref + move,
                              tensor(yaw + angle))
    for a, b in zip(before, after, strict=True):
        # Angles near +-pi may land on either end: compare on the circle.
        assert abs(math.remainder(a.item() - b.item(), 2 * PI)) < 1e-9


def test_broadcasting_shapes():
    g = torch.Generator().manual_seed(0)
    n, c, b = 4, 6, 2
    obj, obj_yaw = torch.randn(n, 3, generator=g), torch.randn(n, generator=g)
    ref, yaw = torch.randn(c, 3, generator=g), torch.randn(c, generator=g)
    pair = pairwise_features(obj, obj_yaw, ref, yaw)
    assert pair.shape == (n, c)
    assert all(t.shape == (n, c) for t in pair)
    # A scalar human yaw and a batch of scenes broadcast too.
    batch = relative_features(obj.expand(b, n, 3)[:, :, None], obj_yaw[None, :, None],
                              ref[None, None], torch.tensor(0.3))
    assert batch.shape == (b, n, c)
    assert all(t.shape == (b, n, c) for t in batch)
    single = relative_features(obj[2], obj_yaw[2], ref[5], yaw[5])
    for whole, one in zip(pair, single, strict=True):
        assert whole[2, 5].item() == pytest.approx(one.item(), abs=1e-6)
    with pytest.raises(ValueError, match="3 coordinates"):
        relative_features(obj[:, :2], obj_yaw, ref, yaw)


def test_features_keep_dtype():
    f64 = torch.float64
    f = pairwise_features(torch.zeros(2, 3, dtype=f64), torch.zeros(2, dtype=f64),
                          torch.ones(3, 3, dtype=f64), torch.zeros(3, dtype=f64))
    assert all(t.dtype == torch.float64 for t in f)


# --------------------------------------------------------------------------- parameters


def test_from_constrained_round_trip_and_accessors():
    params = AffordanceParams.from_constrained(
        mu_d=[0.1, -0.2], sigma_d=0.3, mu_r=[0.5, 4.0], kappa_r=2.0, mu_o=-1.0,
        kappa_o=[1e-6, 1e4], mu_v=0.25, sigma_v=[0.1, 1e-4], dtype=torch.float64)
    assert params.num_types == len(params) == 2
    assert params.unconstrained.shape == (2, 8)
    assert torch.allclose(params.mu_r, tensor(0.5, 4.0 - 2 * PI))
    assert torch.allclose(params.kappa_o, tensor(1e-6, 1e4))
    assert torch.allclose(params.sigma_v, tensor(0.1, 1e-4))
    expected = tensor(0.1, 0.3, 0.5, 2.0, -1.0, 1e-6, 0.25, 0.1)
    assert torch.allclose(params.constrained[0], expected)
    for column, name in enumerate(FIELDS):
        assert torch.equal(params.constrained[:, column], getattr(params, name))


def test_select_cat_to_and_state_dict(tmp_path):
    params = random_params(5, torch.Generator().manual_seed(1))
    assert params[2].num_types == 1
    assert torch.equal(params[2].unconstrained, params.unconstrained[2:3])
    assert torch.equal(params[1:3].unconstrained, params.unconstrained[1:3])
    assert torch.equal(params[torch.tensor([4, 0])].unconstrained, params.unconstrained[[4, 0]])
    assert torch.equal(AffordanceParams.cat([params[:2], params[2:]]).unconstrained,
                       params.unconstrained)
    assert params.to(dtype=torch.float32).dtype == torch.float32
    assert params.to("cpu").device == torch.device("cpu")
    path = tmp_path / "theta.pt"
    torch.save(params.state_dict(), path)
    loaded = AffordanceParams.from_state_dict(torch.load(path, weights_only=True))
    assert torch.equal(loaded.unconstrained, params.unconstrained)
    assert "sigma_d=" in repr(params)


def six_objects(generator: torch.Generator) -> RelativeFeatures:
    """Six random objects in a 2 m cube, relative to a human at (0.5, 0.5, 0.5)."""
    return relative_features(torch.rand(6, 3, generator=generator, dtype=torch.float64) * 2,
                             torch.rand(6, generator=generator, dtype=torch.float64),
                             torch.zeros(6, 3, dtype=torch.float64) + 0.5,
                             torch.zeros(6, dtype=torch.float64))


def test_factor_weights_scale_the_log_density_and_follow_the_types():
    """psi^w: w times log psi per type (w = 0: no factor); selection, cat and to keep the
    weights, the state dict (what learning saves) has none."""
    generator = torch.Generator().manual_seed(3)
    params = random_params(3, generator)
    weight = tensor(0.0, 0.5, 1.0)
    weighted = params.with_weights(weight)
    features = six_objects(generator)
    plain = affordance_log_density(features, params)  # (6, 3)
    torch.testing.assert_close(affordance_log_density(features, weighted), plain * weight)
    types = torch.tensor([0, 1, 2, 2, 1, 0])
    torch.testing.assert_close(affordance_log_density(features, weighted, types),
                               plain[torch.arange(6), types] * weight[types])
    table = log_psi_table(features_points := torch.rand(4, 3, generator=generator,
                                                        dtype=torch.float64),
                          torch.zeros(4, dtype=torch.float64),
                          torch.rand(5, 3, dtype=torch.float64, generator=generator),
                          torch.zeros(5, dtype=torch.float64), weighted,
                          types=torch.tensor([1, 1, 2, 0]))
    assert features_points.shape == (4, 3)
    assert torch.all(table[3] == 0) and torch.all(table[0] != 0)
    assert torch.equal(weighted[1:].weight, weight[1:]) and weighted[2].weight.tolist() == [1.0]
    assert AffordanceParams.cat([params, weighted]).weight.tolist() == [1, 1, 1, 0, 0.5, 1]
    assert AffordanceParams.cat([params, params]).weight is None
    assert weighted.to(dtype=torch.float32).weight.dtype == torch.float32
    assert set(weighted.state_dict()) == {"unconstrained"}
    assert params.with_weights(None).weight is None
    for bad in ([1.0, -0.5, 1.0], [1.0, math.nan, 1.0], [1.0, 1.0]):
        with pytest.raises(ValueError, match="weight"):
            params.with_weights(bad)


@pytest.mark.parametrize("density", ["location", "features"])
def test_tempered_theta_is_psi_to_the_power_w_over_the_features_with_the_jacobian_whole(
        density):
    """tempered(w): log psi' = w (log psi + J) - J + c_m per type, J the log Jacobian
    (2 log d over location, log d over the features), so the same conditionals as
    psi^w over the features; the spreads grow by 1/sqrt(w), the kappas shrink by w,
    weights and shares are kept, w = 1 is Theta itself and w outside (0, 1] is refused."""
    generator = torch.Generator().manual_seed(11)
    params = random_params(3, generator)
    features = six_objects(generator)
    jacobian = (2.0 if density == "location" else 1.0) * features.d.log()[:, None]
    for w in (0.05, 0.5):
        tempered = params.tempered(w)
        gap = (affordance_log_density(features, tempered, density=density)
               - (w * (affordance_log_density(features, params, density=density) + jacobian)
                  - jacobian))  # (6, 3): one constant per type
        torch.testing.assert_close(gap, gap[:1].expand_as(gap))
        torch.testing.assert_close(tempered.sigma_d, params.sigma_d / math.sqrt(w))
        torch.testing.assert_close(tempered.sigma_v, params.sigma_v / math.sqrt(w))
        torch.testing.assert_close(tempered.kappa_r, params.kappa_r * w)
        torch.testing.assert_close(tempered.kappa_o, params.kappa_o * w)
        for name in ("mu_d", "mu_r", "mu_o", "mu_v"):
            assert torch.equal(getattr(tempered, name), getattr(params, name)), name
    torch.testing.assert_close(params.tempered(1.0).unconstrained, params.unconstrained)
    kept = params.with_weights(tensor(0.5, 1.0, 2.0)).with_background(tensor(0.1, 0.2, 0.3))
    assert torch.equal(kept.tempered(0.5).weight, kept.weight)
    assert torch.equal(kept.tempered(0.5).background, kept.background)
    for bad in (0.0, 1.5, math.nan):
        with pytest.raises(ValueError, match="weight must be a number in"):
            params.tempered(bad)


def test_a_background_share_mixes_psi_with_the_room_density_and_follows_the_types():
    """(1 - eps) psi + eps u per type, u = 1 / (2 pi V) (eps = 0: psi; eps = 1: u), before
    the factor weight; selection, cat, to and the state dict (what learning saves) keep
    the shares; bad shares are refused by name."""
    generator = torch.Generator().manual_seed(5)
    params = random_params(3, generator)
    share = tensor(0.0, 0.3, 1.0)
    mixed = params.with_background(share)
    features = six_objects(generator)
    assert pytest.approx(-math.log(2 * PI * BACKGROUND_VOLUME)) == LOG_BACKGROUND
    plain = affordance_log_density(features, params)  # (6, 3)
    expected = torch.log((1 - share) * plain.exp() + share * math.exp(LOG_BACKGROUND))
    torch.testing.assert_close(affordance_log_density(features, mixed), expected)
    torch.testing.assert_close(expected[:, 0], plain[:, 0])
    assert torch.allclose(expected[:, 2], torch.full((6,), LOG_BACKGROUND, dtype=torch.float64))
    types = torch.tensor([0, 1, 2, 2, 1, 0])
    weight = tensor(0.5, 1.0, 2.0)
    torch.testing.assert_close(
        affordance_log_density(features, mixed.with_weights(weight), types),
        expected[torch.arange(6), types] * weight[types])
    assert torch.equal(mixed.with_weights(weight).background, share)
    assert mixed[1:].background.tolist() == [0.3, 1.0]
    assert AffordanceParams.cat([params, mixed]).background.tolist() == [0, 0, 0, 0, 0.3, 1]
    assert AffordanceParams.cat([params, params]).background is None
    assert mixed.to(dtype=torch.float32).background.dtype == torch.float32
    loaded = AffordanceParams.from_state_dict(mixed.state_dict())
    assert torch.equal(loaded.background, share)
    assert AffordanceParams.from_state_dict(params.state_dict()).background is None
    assert mixed.with_background(None).background is None
    for bad in ([0.0, 1.5, 0.0], [0.0, -0.1, 0.0], [0.0, math.nan, 0.0], [0.5, 0.5]):
        with pytest.raises(ValueError, match="background"):
            params.with_background(bad)


@pytest.mark.parametrize(("field", "bad"), [
    ("kappa_r", 0.0), ("kappa_o", -1.0), ("sigma_d", 0.0), ("sigma_v", -0.1),
    ("mu_d", math.nan), ("mu_r", math.inf), ("sigma_v", math.nan), ("kappa_r", math.inf),
])
def test_from_constrained_rejects_bad_values_naming_field_and_type(field, bad):
    values = dict(mu_d=0.0, sigma_d=1.0, mu_r=0.0, kappa_r=1.0, mu_o=0.0, kappa_o=1.0,
                  mu_v=0.0, sigma_v=1.0)
    values[field] = [1.0, bad, 2.0]
    with pytest.raises(ValueError, match=f"{field} of type 1 must be"):
        AffordanceParams.from_constrained(**values)


def test_bad_shapes_and_state_rejected():
    with pytest.raises(ValueError, match=r"\(M, 8\)"):
        AffordanceParams(torch.zeros(3, 7))
    with pytest.raises(ValueError, match="floating"):
        AffordanceParams(torch.zeros(3, 8, dtype=torch.long))
    with pytest.raises(ValueError, match="scalar or"):
        AffordanceParams.from_constrained(mu_d=torch.zeros(2, 2), sigma_d=1.0, mu_r=0.0,
                                          kappa_r=1.0, mu_o=0.0, kappa_o=1.0, mu_v=0.0,
                                          sigma_v=1.0)
    state = {"unconstrained": torch.zeros(2, 8)}
    state["unconstrained"][1, 3] = math.nan
    with pytest.raises(ValueError, match="log_kappa_r of type 1 must be finite"):
        AffordanceParams.from_state_dict(state)


# --------------------------------------------------------------------------- density


@pytest.mark.parametrize("density", DENSITIES)
def test_density_matches_torch_distributions(density):
    g = torch.Generator().manual_seed(2)
    params = random_params(3, g)
    features = random_features((7, 5), g)
    ours = affordance_log_density(features, params, density=density)
    assert ours.shape == (7, 5, 3)
    assert torch.allclose(ours, reference_log_density(features, params, density), rtol=1e-6,
                          atol=1e-6)


def test_the_two_forms_differ_by_the_jacobian_only():
    g = torch.Generator().manual_seed(12)
    params = random_params(2, g)
    features = random_features((40,), g)
    location = affordance_log_density(features, params)  # the default
    torch.testing.assert_close(location, affordance_log_density(features, params,
                                                                density="location"))
    torch.testing.assert_close(location + features.d.log()[:, None],
                               affordance_log_density(features, params, density="features"))
    with pytest.raises(ValueError, match=r"affordance_density must be one of \('location', "
                                         r"'features'\), got 'volume'"):
        affordance_log_density(features, params, density="volume")


def _integral_over_location(params: AffordanceParams, density: str, step: float = 0.05,
                            num_yaws: int = 16) -> float:
    """The midpoint-rule integral of psi over a 3 x 3 x 2.4 m box around a torso at
    (0, 0, 1.2) facing +x, and over the object's yaw."""
    axis = torch.arange(-1.5 + step / 2, 1.5, step, dtype=torch.float64)
    heights = torch.arange(step / 2, 2.4, step, dtype=torch.float64)
    grid = torch.stack(torch.meshgrid(axis, axis, heights, indexing="ij"), -1).reshape(-1, 3)
    reference = torch.tensor([0.0, 0.0, 1.2], dtype=torch.float64)
    total = 0.0
    for yaw in 2 * math.pi * torch.arange(num_yaws, dtype=torch.float64) / num_yaws:
        features = relative_features(grid, yaw.expand(len(grid)), reference,
                                     torch.zeros((), dtype=torch.float64))
        psi = affordance_log_density(features, params, density=density).exp()[:, 0]
        total += float(psi.sum()) * step ** 3 * (2 * math.pi / num_yaws)
    return total


def test_psi_is_a_density_over_the_objects_location_and_yaw():
    """Its mass inside a box that holds the affordance is 1 (to the grid's resolution and
    the ignored truncation d >= |v|). The density over the features is not one over space:
    it weighs every point by d more (dx dy dz = d dd dr dv), so over space it integrates to
    E[d] = exp(mu_d + sigma_d^2 / 2), 0.816 here."""
    params = AffordanceParams.from_constrained(
        mu_d=math.log(0.8), sigma_d=0.2, mu_r=0.4, kappa_r=3.0, mu_o=2.0, kappa_o=1.5,
        mu_v=-0.1, sigma_v=0.1, dtype=torch.float64)
    assert _integral_over_location(params, "location") == pytest.approx(1.0, abs=0.02)
    features_mass = _integral_over_location(params, "features")  # E[d] of the log-normal
    assert features_mass == pytest.approx(math.exp(math.log(0.8) + 0.2 ** 2 / 2), rel=0.02)


def test_density_with_per_object_types_gathers_the_type():
    g = torch.Generator().manual_seed(3)
    params = random_params(4, g)
    features = random_features((6, 9), g)
    types = torch.randint(0, 4, (6, 1), generator=g)
    picked = affordance_log_density(features, params, types)
    assert picked.shape == (6, 9)
    full = affordance_log_density(features, params)
    assert torch.allclose(picked, full.gather(-1, types.expand(6, 9)[..., None])[..., 0])


def test_density_is_differentiable_in_theta():
    g = torch.Generator().manual_seed(4)
    theta = random_params(2, g).unconstrained.requires_grad_()
    value = affordance_log_density(random_features((10,), g), AffordanceParams(theta)).sum()
    (grad,) = torch.autograd.grad(value, theta)
    assert grad.isfinite().all()


def scipy_log_density(features: RelativeFeatures, params: AffordanceParams) -> np.ndarray:
    """float64 scipy reference of the density over location, features (...,) -> (..., M)."""
    d, r, o, v = (t.double().numpy()[..., None] for t in features)
    p = params.to(dtype=torch.float64)
    mu_d, sigma_d, mu_r, kappa_r, mu_o, kappa_o, mu_v, sigma_v = (
        getattr(p, name).numpy() for name in FIELDS)
    return (stats.lognorm.logpdf(d, s=sigma_d, scale=np.exp(mu_d))
            + stats.vonmises.logpdf(r, kappa_r, loc=mu_r)
            + stats.vonmises.logpdf(o, kappa_o, loc=mu_o)
            + stats.norm.logpdf(v, loc=mu_v, scale=sigma_v) - np.log(d))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_density_stable_at_extreme_concentrations_and_widths(dtype):
    params = AffordanceParams.from_constrained(
        mu_d=[0.0, 0.5, -1.0, 0.2], sigma_d=[1e-4, 0.3, 2.0, 1e-4],
        mu_r=[0.3, -2.0, 3.1, 0.0], kappa_r=[1e4, 1e-6, 1e4, 1e-6],
        mu_o=[-1.0, 0.7, -3.1, 2.0], kappa_o=[1e-6, 1e4, 1e4, 1e-6],
        mu_v=[0.0, -0.4, 0.4, 0.1], sigma_v=[1e-4, 1e-4, 0.5, 1e-4], dtype=dtype)
    g = torch.Generator().manual_seed(5)
    far = random_features((50,), g, dtype)
    # Points near each mode, where large kappa and small sigma stress cancellation.
    near = RelativeFeatures(
        (params.mu_d.double().exp() * (1 + 1e-4 * torch.randn(50, 4, generator=g,
                                                               dtype=torch.float64))).to(dtype),
        wrap_angles(params.mu_r + 1e-2 * torch.randn(50, 4, generator=g, dtype=dtype)),
        wrap_angles(params.mu_o + 1e-2 * torch.randn(50, 4, generator=g, dtype=dtype)),
        params.mu_v + 1e-4 * torch.randn(50, 4, generator=g, dtype=dtype))
    for features in (far, RelativeFeatures(*(t.reshape(-1) for t in near))):
        ours = affordance_log_density(features, params)
        assert ours.isfinite().all()
        expected = scipy_log_density(features, params)
        assert np.allclose(ours.double().numpy(), expected, rtol=2e-6, atol=5e-4)


def test_density_extremes_match_float64():
    g = torch.Generator().manual_seed(6)
    params64 = AffordanceParams.from_constrained(
        mu_d=0.1, sigma_d=[1e-4, 1.0], mu_r=1.0, kappa_r=[1e4, 1e-6], mu_o=-1.0,
        kappa_o=[1e-6, 1e4], mu_v=0.3, sigma_v=[1.0, 1e-4], dtype=torch.float64)
    features32 = random_features((200,), g, torch.float32)
    features64 = RelativeFeatures(*(t.double() for t in features32))
    ours = affordance_log_density(features32, params64.to(dtype=torch.float32)).double()
    exact = affordance_log_density(features64, params64.to(dtype=torch.float32).to(
        dtype=torch.float64))
    assert ours.isfinite().all()
    assert torch.allclose(ours, exact, rtol=2e-6, atol=1e-4)


def test_log_psi_table_matches_density_and_does_not_depend_on_chunks():
    g = torch.Generator().manual_seed(7)
    n, c = 5, 23
    obj, obj_yaw = torch.randn(n, 3, generator=g), torch.randn(n, generator=g)
    ref, yaw = torch.randn(c, 3, generator=g), torch.randn(c, generator=g)
    params = random_params(3, g, torch.float32)
    table = log_psi_table(obj, obj_yaw, ref, yaw, params)
    assert table.shape == (n, c, 3)
    direct = affordance_log_density(pairwise_features(obj, obj_yaw, ref, yaw), params)
    # Vectorised kernels may round the last bit differently for other sizes.
    assert torch.allclose(table, direct, rtol=1e-6, atol=1e-6)
    assert torch.allclose(log_psi_table(obj, obj_yaw, ref, yaw, params, chunk_size=4), table,
                          rtol=1e-6, atol=1e-6)
    types = torch.tensor([2, 0, 1, 1, 0])
    typed = log_psi_table(obj, obj_yaw, ref, yaw, params, types, chunk_size=7)
    assert typed.shape == (n, c)
    assert torch.allclose(typed, table[torch.arange(n), :, types], rtol=1e-6, atol=1e-6)


def test_log_psi_mass_is_the_logsumexp_over_the_places_in_any_blocks():
    """log_psi_mass sums psi over the places, in blocks of places when C is large (here
    one place per block), and names an empty set of places."""
    g = torch.Generator().manual_seed(3)
    params = random_params(3, g, torch.float64)
    places, place_yaw = torch.randn(6, 3, generator=g, dtype=torch.float64), torch.randn(
        6, generator=g, dtype=torch.float64)
    for c in (17, TABLE_CHUNK_ELEMENTS):  # one block of 6 places; six blocks of one
        ref = torch.randn(c, 3, generator=g, dtype=torch.float64)
        yaw = torch.randn(c, generator=g, dtype=torch.float64)
        mass = log_psi_mass(places, place_yaw, ref, yaw, params, 1)
        table = log_psi_table(places, place_yaw, ref, yaw, params)[..., 1]  # (6, C)
        assert mass.shape == (c,) and mass.dtype == torch.float64
        torch.testing.assert_close(mass, torch.logsumexp(table, 0), rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="at least one place"):
        log_psi_mass(places[:0], place_yaw[:0], ref, yaw, params, 0)


def test_log_psi_table_at_extremes_matches_float64_and_the_feature_path():
    params = AffordanceParams.from_constrained(
        mu_d=[0.0, 0.5, 0.2], sigma_d=[1e-4, 0.3, 1e-4], mu_r=[0.3, -2.0, 0.0],
        kappa_r=[1e4, 1e-6, 1e4], mu_o=[-1.0, 0.7, 2.0], kappa_o=[1e-6, 1e4, 1e4],
        mu_v=[0.0, -0.4, 0.1], sigma_v=[1e-4, 1e-4, 1e-4])
    g = torch.Generator().manual_seed(23)
    n, c = 10, 200
    obj, obj_yaw = 4 * torch.rand(n, 3, generator=g), 6 * torch.rand(n, generator=g) - 3
    # Candidates about 1 m behind each object, facing it: near the modes.
    ref = obj[torch.arange(c) % n] + 1e-3 * torch.randn(c, 3, generator=g)
    ref[:, 0] -= 1.0
    yaw = obj_yaw[torch.arange(c) % n] + 1e-3 * torch.randn(c, generator=g)
    inputs64 = [t.double() for t in (obj, obj_yaw, ref, yaw)]
    params64 = params.to(dtype=torch.float64)
    table32 = log_psi_table(obj, obj_yaw, ref, yaw, params)
    table64 = log_psi_table(*inputs64, params64)
    assert table32.isfinite().all()
    via_features = affordance_log_density(pairwise_features(*inputs64), params64)
    assert torch.allclose(table64, via_features, rtol=1e-12, atol=1e-9)
    # float32 geometry rounds positions by ~2e-7 m, i.e. ~2e-3 sigma at sigma = 1e-4.
    assert torch.allclose(table32.double(), table64, rtol=1e-4, atol=1e-2)


@pytest.mark.parametrize("device", DEVICES)
def test_results_stay_on_the_input_device(device):
    g = torch.Generator().manual_seed(8)
    params = random_params(2, g, torch.float32).to(device)
    obj, ref = torch.randn(3, 3, device=device), torch.randn(4, 3, device=device)
    table = log_psi_table(obj, torch.zeros(3, device=device), ref, torch.zeros(4, device=device),
                          params)
    assert table.device.type == device
    prior = AffordancePrior(device=device)
    assert prior.sample(3, torch.Generator(device).manual_seed(0)).device.type == device
    features = pairwise_features(obj, torch.zeros(3, device=device), ref,
                                 torch.zeros(4, device=device))
    assignment = torch.tensor([0, 1, 1, 0], device=device).repeat(3)
    flat = RelativeFeatures(*(t.reshape(-1) for t in features))
    assert map_update_batched(flat, assignment, 3, prior).device.type == device


# --------------------------------------------------------------------------- prior


def test_prior_log_prob_matches_torch_distributions():
    prior = AffordancePrior(loc=torch.linspace(-1.0, 1.0, 8, dtype=torch.float64),
                            scale=torch.linspace(0.5, 4.0, 8, dtype=torch.float64))
    params = random_params(6, torch.Generator().manual_seed(9))
    theta = params.unconstrained
    expected = torch.zeros(6, dtype=torch.float64)
    for column in range(8):
        loc, scale = prior.loc[column], prior.scale[column]
        dist = VonMises(loc, scale**-2) if column in (2, 4) else Normal(loc, scale)
        expected += dist.log_prob(theta[:, column])
    assert torch.allclose(prior.log_prob(params), expected, rtol=1e-6)


def test_prior_angle_log_prob_does_not_depend_on_the_representative():
    prior = AffordancePrior()
    params = random_params(3, torch.Generator().manual_seed(10))
    shifted = params.unconstrained.clone()
    shifted[:, [2, 4]] += 2 * PI
    assert torch.allclose(prior.log_prob(params), prior.log_prob(AffordanceParams(shifted)))


def test_prior_sampling_is_deterministic_per_seed():
    prior = AffordancePrior()
    a = prior.sample(100, torch.Generator().manual_seed(11))
    b = prior.sample(100, torch.Generator().manual_seed(11))
    c = prior.sample(100, torch.Generator().manual_seed(12))
    assert torch.equal(a.unconstrained, b.unconstrained)
    assert not torch.equal(a.unconstrained, c.unconstrained)
    assert a.num_types == 100 and a.unconstrained.isfinite().all()
    assert bool((a.mu_r >= -PI).all() & (a.mu_r < PI).all())


@pytest.mark.parametrize("scale", [0.1, 0.5, 2.0, 10.0])
def test_prior_samples_follow_the_prior(scale):
    prior = AffordancePrior(loc=torch.tensor([0.5, -1.0, 2.5, 0.0, -2.0, 1.0, 0.0, 0.0]),
                            scale=scale, dtype=torch.float64)
    draws = prior.sample(4000, torch.Generator().manual_seed(13)).unconstrained
    kappa = scale**-2
    for column, loc in ((2, 2.5), (4, -2.0)):
        # scipy's von Mises lives on [loc - pi, loc + pi); the draws on [-pi, pi).
        centred = loc + wrap_angles(draws[:, column] - loc)
        assert stats.kstest(centred.numpy(), stats.vonmises(kappa, loc=loc).cdf).pvalue > 1e-3
    for column, loc in ((0, 0.5), (1, -1.0), (5, 1.0)):
        assert stats.kstest(draws[:, column].numpy(), stats.norm(loc, scale).cdf).pvalue > 1e-3


def test_prior_validation_and_mode():
    with pytest.raises(ValueError, match="scale of log_kappa_o must be positive"):
        AffordancePrior(scale=[1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="loc of mu_d must be finite"):
        AffordancePrior(loc=[math.nan] + [0.0] * 7)
    mode = AffordancePrior(loc=[0.1, 0.2, 4.0, 0.4, 0.5, 0.6, 0.7, 0.8]).mode()
    assert mode.num_types == 1
    assert mode.mu_r.item() == pytest.approx(4.0 - 2 * PI)
    assert mode.sigma_v.item() == pytest.approx(math.exp(0.8))


# --------------------------------------------------------------------------- MAP


def sample_features(theta: dict, n: int, seed: int) -> RelativeFeatures:
    """n objects drawn from the affordance with constrained parameters ``theta`` (numpy/scipy)."""
    rng = np.random.default_rng(seed)
    d = np.exp(rng.normal(theta["mu_d"], theta["sigma_d"], n))
    r = stats.vonmises.rvs(theta["kappa_r"], loc=theta["mu_r"], size=n, random_state=rng)
    o = stats.vonmises.rvs(theta["kappa_o"], loc=theta["mu_o"], size=n, random_state=rng)
    v = rng.normal(theta["mu_v"], theta["sigma_v"], n)
    return RelativeFeatures(*(wrap_angles(torch.as_tensor(x)) if i in (1, 2) else
                              torch.as_tensor(x) for i, x in enumerate((d, r, o, v))))


THETA = dict(mu_d=0.7, sigma_d=0.25, mu_r=0.4, kappa_r=4.0, mu_o=-2.8, kappa_o=20.0,
             mu_v=-0.3, sigma_v=0.15)


def log_posterior(theta: torch.Tensor, features: RelativeFeatures, prior: AffordancePrior,
                  weights: torch.Tensor | None = None) -> torch.Tensor:
    params = AffordanceParams(theta[None])
    log_lik = affordance_log_density(features, params)[..., 0]
    if weights is not None:
        log_lik = log_lik * weights
    return log_lik.sum() + prior.log_prob(params)[0]


@pytest.mark.parametrize(("prior", "weighted"), [
    (AffordancePrior(dtype=torch.float64), False),
    (AffordancePrior(dtype=torch.float64), True),
    (AffordancePrior(loc=[0.0, -1.0, 1.0, 0.5, -1.0, 0.5, 0.2, -1.0], scale=0.7,
                     dtype=torch.float64), False),
])
def test_map_is_a_local_maximum_of_the_log_posterior(prior, weighted):
    features = sample_features(THETA, 40, seed=14)
    weights = (torch.rand(40, generator=torch.Generator().manual_seed(15), dtype=torch.float64)
               if weighted else None)
    best = map_update(features, prior, weights).unconstrained[0]
    theta = best.clone().requires_grad_()
    value = log_posterior(theta, features, prior, weights)
    (grad,) = torch.autograd.grad(value, theta)
    assert grad.abs().max() < 1e-6
    g = torch.Generator().manual_seed(16)
    directions = torch.cat([torch.eye(8, dtype=torch.float64),
                            torch.randn(20, 8, generator=g, dtype=torch.float64)])
    directions = directions / directions.norm(dim=1, keepdim=True)
    for step in (1e-3, 1e-2, 1e-1):
        for direction in directions:
            for sign in (1.0, -1.0):
                perturbed = log_posterior(best + sign * step * direction, features, prior, weights)
                assert perturbed <= value + 1e-9


def test_kappa_max_gives_the_constrained_map():
    """With kappa_r = 4 and kappa_o = 20 in the data and kappa_max = 2, both concentrations
    sit on the bound, every other coordinate is the unconstrained MAP's (the means mu_r
    and mu_o up to the prior's pull, which weighs more against a smaller kappa), and the
    bound is
    the best kappa on a grid below it (the log posterior in log kappa is concave there);
    a bound above both leaves the MAP as it is."""
    prior = AffordancePrior(dtype=torch.float64)
    features = sample_features(THETA, 200, seed=18)
    free = map_update(features, prior).unconstrained[0]
    capped = map_update(features, prior, kappa_max=2.0).unconstrained[0]
    kappa_columns = [3, 5]  # log kappa_r, log kappa_o
    torch.testing.assert_close(capped[kappa_columns], torch.full((2,), math.log(2.0),
                                                                dtype=torch.float64))
    others = [c for c in range(8) if c not in kappa_columns]
    torch.testing.assert_close(capped[others], free[others], atol=1e-4, rtol=0)
    for column in kappa_columns:
        grid = capped.repeat(50, 1)
        grid[:, column] = torch.linspace(math.log(0.05), math.log(2.0), 50)
        values = torch.stack([log_posterior(row, features, prior) for row in grid])
        assert int(values.argmax()) == 49
    loose = map_update(features, prior, kappa_max=1e3).unconstrained[0]
    torch.testing.assert_close(loose, free)


def test_parameter_recovery_from_5000_samples():
    features = sample_features(THETA, 5000, seed=17)
    fit = map_update(RelativeFeatures(*(t.float() for t in features)), AffordancePrior())
    assert fit.dtype == torch.float32
    got = {name: getattr(fit, name).item() for name in FIELDS}
    assert got["mu_d"] == pytest.approx(THETA["mu_d"], rel=0.02)
    assert math.exp(got["mu_d"]) == pytest.approx(math.exp(THETA["mu_d"]), rel=0.02)
    for name in ("sigma_d", "sigma_v"):
        assert got[name] == pytest.approx(THETA[name], rel=0.05)
    for name in ("kappa_r", "kappa_o"):
        assert got[name] == pytest.approx(THETA[name], rel=0.10)
    for name in ("mu_r", "mu_o"):
        assert abs(math.remainder(got[name] - THETA[name], 2 * PI)) < 0.05
    assert got["mu_v"] == pytest.approx(THETA["mu_v"], abs=0.01)


def test_batched_equals_per_type_and_empty_type_gets_prior_mode():
    prior = AffordancePrior(loc=[0.1, -0.5, 3.5, 0.3, -0.4, 1.0, 0.2, -2.0], scale=3.0,
                            dtype=torch.float64)
    thetas = [THETA, dict(THETA, mu_d=-0.5, kappa_r=0.5, mu_v=0.6),
              dict(THETA, sigma_d=0.8, mu_o=1.0, kappa_o=1.0)]
    parts = [sample_features(theta, n, seed=20 + i)
             for i, (theta, n) in enumerate(zip(thetas, (30, 1, 55), strict=True))]
    labels = [0, 1, 3]  # type 2 has no objects
    features = RelativeFeatures(*(torch.cat(column) for column in zip(*parts, strict=True)))
    assignment = torch.cat([torch.full((p.shape[0],), k) for p, k in zip(parts, labels,
                                                                       strict=True)])
    order = torch.randperm(assignment.numel(), generator=torch.Generator().manual_seed(21))
    shuffled = RelativeFeatures(*(t[order] for t in features))
    batched = map_update_batched(shuffled, assignment[order], 4, prior)
    assert batched.num_types == 4
    for part, k in zip(parts, labels, strict=True):
        single = map_update(part, prior)
        assert torch.allclose(batched[k].unconstrained, single.unconstrained, rtol=1e-9,
                              atol=1e-9)
    assert torch.allclose(batched[2].unconstrained, prior.mode().unconstrained, atol=1e-12)
    empty = RelativeFeatures(*(torch.zeros(0, dtype=torch.float64) for _ in range(4)))
    assert torch.allclose(map_update(empty, prior).unconstrained, prior.mode().unconstrained,
                          atol=1e-12)


def test_identical_angles_cap_kappa_without_nan():
    n = 25
    features = RelativeFeatures(torch.full((n,), 1.5), torch.full((n,), 0.7),
                                torch.full((n,), -3.0), torch.full((n,), 0.2))
    fit = map_update(features, AffordancePrior())
    assert fit.unconstrained.isfinite().all()
    assert fit.kappa_r.item() == pytest.approx(KAPPA_MAX, rel=1e-5)
    assert fit.kappa_o.item() == pytest.approx(KAPPA_MAX, rel=1e-5)
    assert fit.mu_r.item() == pytest.approx(0.7, abs=1e-5)
    assert fit.mu_o.item() == pytest.approx(-3.0, abs=1e-5)
    # identical distances and heights: the joint MAP sigma collapses onto the floor
    assert fit.sigma_d.item() == pytest.approx(SIGMA_MIN, rel=1e-4)
    assert fit.sigma_v.item() == pytest.approx(SIGMA_MIN, rel=1e-4)
    assert affordance_log_density(features, fit).isfinite().all()


@pytest.mark.parametrize("n", [2, 8, 1000])
def test_uniform_angles_give_small_positive_kappa(n):
    angles = wrap_angles(torch.arange(n, dtype=torch.float64) * (2 * PI / n))
    features = RelativeFeatures(torch.ones(n, dtype=torch.float64), angles, angles,
                                torch.zeros(n, dtype=torch.float64))
    fit = map_update(features, AffordancePrior())
    assert fit.unconstrained.isfinite().all()
    assert 0.0 < fit.kappa_r.item() < 0.2
    assert 0.0 < fit.kappa_o.item() < 0.2


def test_one_object_gives_finite_sigma_from_the_prior():
    one = RelativeFeatures(tensor(1.3), tensor(0.2), tensor(-0.1), tensor(0.4))
    wide = map_update(one, AffordancePrior())
    assert wide.unconstrained.isfinite().all()
    assert wide.mu_d.item() == pytest.approx(math.log(1.3), abs=1e-6)
    assert wide.sigma_d.item() == pytest.approx(SIGMA_MIN)
    # With an informative prior on log sigma (scale 1), the one object gives
    # sigma = exp(loc - W scale^2) = exp(-1), up to the 1e-6 pull of the prior on the mean.
    scale = torch.full((8,), 10.0, dtype=torch.float64)
    scale[[1, 7]] = 1.0
    narrow = map_update(one, AffordancePrior(scale=scale))
    assert narrow.sigma_d.item() == pytest.approx(math.exp(-1.0), rel=1e-5)
    assert narrow.sigma_v.item() == pytest.approx(math.exp(-1.0), rel=1e-5)
    # m(s) = W y e^{-2s} / (W e^{-2s} + 1 / tau_m^2) with s = -1, tau_m = 10
    assert narrow.mu_v.item() == pytest.approx(0.4 * math.e**2 / (math.e**2 + 0.01), rel=1e-5)


def test_map_update_validates_inputs():
    features = sample_features(THETA, 5, seed=22)
    with pytest.raises(ValueError, match="assignment must lie"):
        map_update_batched(features, torch.tensor([0, 1, 2, 0, 3]), 3, AffordancePrior())
    with pytest.raises(ValueError, match="weights"):
        map_update(features, AffordancePrior(), torch.tensor([1.0, -1.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="entries"):
        map_update_batched(features, torch.zeros(4, dtype=torch.long), 1, AffordancePrior())
    for bad in (0.0, 1e5, True, "2"):
        with pytest.raises(ValueError, match="kappa_max must be a number"):
            map_update(features, AffordancePrior(), kappa_max=bad)


# --------------------------------------------------------------------------- posterior draws


def _drawn_features(num: int, seed: int) -> RelativeFeatures:
    """``num`` objects drawn from one known Theta (float64)."""
    generator = torch.Generator().manual_seed(seed)
    d = torch.exp(math.log(0.8) + 0.3 * torch.randn(num, generator=generator,
                                                    dtype=torch.float64))
    torch.manual_seed(seed)
    r = VonMises(torch.tensor(0.2, dtype=torch.float64),
                 torch.tensor(3.0, dtype=torch.float64)).sample((num,))
    o = VonMises(torch.tensor(2.5, dtype=torch.float64),
                 torch.tensor(0.5, dtype=torch.float64)).sample((num,))
    v = -0.2 + 0.1 * torch.randn(num, generator=generator, dtype=torch.float64)
    return RelativeFeatures(d, r, o, v)


QUANTILES = (0.1, 0.25, 0.5, 0.75, 0.9)


def _grid_quantiles(values: torch.Tensor, mass: torch.Tensor) -> torch.Tensor:
    """The :data:`QUANTILES` of a 1-D grid distribution (``values`` ascending)."""
    cdf = mass.cumsum(0) / mass.sum()
    return values[torch.searchsorted(cdf, torch.tensor(QUANTILES, dtype=cdf.dtype))]


def _grid_normal_posterior(y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Quantiles of mu and of log sigma under p(mu, sigma) ~ 1 / sigma, on a grid."""
    mu = torch.linspace(float(y.mean()) - 3.0, float(y.mean()) + 3.0, 1201, dtype=torch.float64)
    log_sigma = torch.linspace(-6.0, 2.0, 401, dtype=torch.float64)
    m, s = torch.meshgrid(mu, log_sigma, indexing="ij")
    log_like = -y.numel() * s - ((y - m[..., None]) ** 2).sum(-1) / (2.0 * torch.exp(2.0 * s))
    p = torch.softmax(log_like.flatten(), 0).reshape(log_like.shape)
    return _grid_quantiles(mu, p.sum(1)), _grid_quantiles(log_sigma, p.sum(0))


def _grid_von_mises_posterior(x: torch.Tensor) -> tuple[float, torch.Tensor]:
    """Circular mean of mu and quantiles of log kappa under a flat p(mu, kappa), on a grid."""
    mu = torch.linspace(-PI, PI, 721, dtype=torch.float64)[:-1]
    log_kappa = torch.linspace(math.log(1e-6), math.log(KAPPA_MAX), 1501, dtype=torch.float64)
    m, t = torch.meshgrid(mu, log_kappa, indexing="ij")
    kappa = t.exp()
    log_like = (kappa * torch.cos(x - m[..., None]).sum(-1)
                - x.numel() * (torch.special.i0e(kappa).log() + kappa) + t)
    p = torch.softmax(log_like.flatten(), 0).reshape(log_like.shape)
    return (float(torch.atan2((p * m.sin()).sum(), (p * m.cos()).sum())),
            _grid_quantiles(log_kappa, p.sum(0)))


def _assert_quantiles(drawn: torch.Tensor, expected: torch.Tensor) -> None:
    """The draws' :data:`QUANTILES` within a tenth of the expected 10-90 % range."""
    got = torch.quantile(drawn, torch.tensor(QUANTILES, dtype=drawn.dtype))
    tolerance = 0.1 * float(expected[-1] - expected[0])
    assert torch.allclose(got, expected, atol=tolerance, rtol=0), (got, expected)


@pytest.mark.parametrize("num", [3, 12, 60])
def test_posterior_draws_match_the_exact_posterior_on_a_grid(num):
    """From the MAP and the count alone, the draws follow each term's posterior given the
    objects' features, computed on a grid from the features themselves."""
    features = _drawn_features(num, seed=num)
    theta = map_update(features, AffordancePrior(dtype=torch.float64))
    copies = AffordanceParams(theta.unconstrained.expand(3000, 8))  # 3000 independent draws
    draws = posterior_draw(copies, [num] * 3000, torch.Generator().manual_seed(0)).unconstrained
    for loc, log_scale, y in ((0, 1, features.d.log()), (6, 7, features.v)):
        mu, log_sigma = _grid_normal_posterior(y)
        _assert_quantiles(draws[:, loc], mu)
        _assert_quantiles(draws[:, log_scale], log_sigma)
    for loc, log_kappa, x in ((2, 3, features.r), (4, 5, features.o)):
        circular_mean, log_kappas = _grid_von_mises_posterior(x)
        drawn_mean = math.atan2(float(draws[:, loc].sin().mean()),
                                float(draws[:, loc].cos().mean()))
        assert abs(float(wrap_angles(torch.tensor(drawn_mean - circular_mean)))) < 0.1
        _assert_quantiles(draws[:, log_kappa], log_kappas)


def test_posterior_draws_narrow_with_the_count_and_keep_what_is_not_drawn():
    """Many objects: the draws stay at the MAP; fewer than 2: the MAP itself. Weights,
    background shares, dtype and the generator's determinism carry through."""
    theta = AffordanceParams.from_constrained(
        mu_d=[math.log(0.8)] * 3, sigma_d=[0.3] * 3, mu_r=[0.2] * 3, kappa_r=[3.0] * 3,
        mu_o=[2.5] * 3, kappa_o=[0.5] * 3, mu_v=[-0.2] * 3, sigma_v=[0.1] * 3)
    theta = theta.with_weights([1.0, 0.5, 0.0]).with_background([0.1, 0.2, 0.3])
    first = posterior_draw(theta, [100000, 1, 0], torch.Generator().manual_seed(4))
    again = posterior_draw(theta, torch.tensor([100000, 1, 0]), torch.Generator().manual_seed(4))
    assert torch.equal(first.unconstrained, again.unconstrained)
    assert first.dtype == theta.dtype
    assert torch.equal(first.weight, theta.weight)
    assert torch.equal(first.background, theta.background)
    assert torch.equal(first.unconstrained[1:], theta.unconstrained[1:])
    assert torch.allclose(first.constrained[0], theta.constrained[0], rtol=0.03, atol=0.03)
    assert not torch.equal(first.unconstrained[0], theta.unconstrained[0])


@pytest.mark.parametrize("counts, match", [
    ([3, 4], "shape"), ([3.5, 1, 2], "integer"), ([-1, 2, 2], "integer"),
    ([float("nan"), 2, 2], "integer"), ("many", "numbers")])
def test_posterior_draw_refuses_bad_counts_by_name(counts, match):
    theta = AffordancePrior().sample(3, torch.Generator().manual_seed(0))
    with pytest.raises(ValueError, match=f"counts.*{match}|{match}.*counts"):
        posterior_draw(theta, counts, torch.Generator().manual_seed(0))
