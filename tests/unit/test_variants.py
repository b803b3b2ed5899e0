"""The analytic baseline family: names, selections, Q per variant, what eig(Q) can tell."""

import json

import numpy as np
import pytest

from vsgym.cameras import PinholeCamera
from vsgym.controllers import AdaptiveGain
from vsgym.controllers import robustness as rb
from vsgym.controllers.variants import (
    Variant,
    describe,
    goal_depths,
    linearized_closed_loop,
    parse_variant,
    select_variants,
    variant_family,
    with_gains,
)
from vsgym.targets import get_target

CAM = PinholeCamera(800, 400, 400, 800, 800)
SQUARE = get_target("square")
D_SQUARE = np.array([1.0, -1.0, -1.0, 1.0])  # the maps' worst direction on the square


def _q(variant, target, camera_hat=CAM, depth_hat=None, camera=CAM):
    uv, depth, _ = rb.goal_image(camera, target)
    z_hat = depth if depth_hat is None else depth_hat
    feats = rb.feature_factory(variant.features, target)(camera_hat)
    return rb.closed_loop_matrix(feats, camera, uv, depth, variant.goal_depths(z_hat))


def test_names_round_trip_and_bare_names_take_the_defaults():
    for v in variant_family(7):
        assert parse_variant(v.name) == v and str(v) == v.name
    assert parse_variant("points") == Variant("points", "current", "estimated")
    assert parse_variant("sdelta", depth="desired") == Variant("sdelta", "current", "desired")
    assert Variant("points", "mean", "constant").env_kwargs() == {
        "base": "points",
        "base_interaction": "mean",
        "base_depth": "constant",
    }


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("points/current", "FEATURES/INTERACTION/DEPTH"),
        ("lines/current/desired", "variant features must be one of"),
        ("points/now/desired", "variant interaction must be one of"),
        ("points/current/true", "variant depth must be one of"),
        ("invariant/current/constant", "rank 3"),
    ],
)
def test_bad_names_raise(text, message):
    with pytest.raises(ValueError, match=message):
        parse_variant(text)


def test_selections_expand_patterns_and_the_family():
    assert len(variant_family(4)) == 27 and len(variant_family(6)) == 33
    assert {v.features for v in variant_family(4)} == {"points", "sdelta", "it"}
    assert select_variants("all", 4) == variant_family(4)
    sel = select_variants("points/*/constant, points/current/constant, it/mean/desired", 4)
    assert [v.name for v in sel] == [
        "points/current/constant",
        "points/desired/constant",
        "points/mean/constant",
        "it/mean/desired",
    ]
    assert len(select_variants("*/current/*", 7)) == 11  # invariant has no constant depth
    with pytest.raises(ValueError, match="need >= 6 points"):
        select_variants("invariant/current/desired", 4)
    with pytest.raises(ValueError, match="no variant selected"):
        select_variants("invariant/*/*", 4)
    with pytest.raises(ValueError, match="variant part must be one of"):
        select_variants("points/*/oracle", 4)
    with pytest.raises(TypeError):
        parse_variant(3)


def test_a_variant_carries_the_env_base_gain_by_name():
    v = parse_variant("points/current/constant@6")
    assert v == Variant("points", "current", "constant", 6.0) and v.name.endswith("@6")
    assert parse_variant(v.name) == v and parse_variant("points@0.5").gain == 0.5
    assert v.env_kwargs()["base_gain"] == 6.0
    assert "base_gain" not in Variant("points").env_kwargs()  # the env's default
    assert v.local_class == Variant("points", "current", "constant").local_class
    assert describe(v)["gain"] == 6.0 and "gain" not in describe(Variant("points"))
    sel = select_variants("points/*/constant@2, it/current/constant", 4)
    assert [x.gain for x in sel] == [2.0, 2.0, 2.0, None]
    assert {x.gain for x in select_variants("all@3", 4)} == {3.0}
    tuned = with_gains(sel[:2], [1, 4])
    assert [x.name for x in tuned] == [
        "points/current/constant@1",
        "points/current/constant@4",
        "points/desired/constant@1",
        "points/desired/constant@4",
    ]
    for bad in ("points@0", "points@-1", "points@fast", "points@nan", "points/current/constant@"):
        with pytest.raises(ValueError, match="gain"):
            parse_variant(bad)
    with pytest.raises(ValueError, match="gain"):
        with_gains(sel, [1.0, float("inf")])
    with pytest.raises(ValueError, match="at least one gain"):
        with_gains(sel, [])
    with pytest.raises(TypeError, match="gain must be a number"):
        Variant("points", gain="2")


def test_a_variant_takes_visp_adaptive_gain_by_name():
    v = parse_variant("points/current/constant@24:3")
    assert v.gain == AdaptiveGain(24.0, 3.0, 30.0) and v.name.endswith("@24:3:30")
    assert parse_variant(v.name) == v
    # JSON records and env kwargs hold its text, which the env parses back
    assert v.env_kwargs()["base_gain"] == "24:3:30" and describe(v)["gain"] == "24:3:30"
    assert json.loads(json.dumps(describe(v)))["gain"] == "24:3:30"
    mixed = with_gains([Variant("points", "current", "constant")], [8, AdaptiveGain(24, 3)])
    assert [x.name for x in mixed] == [
        "points/current/constant@8",
        "points/current/constant@24:3:30",
    ]
    assert {x.gain for x in select_variants("points/*/constant@12:4", 4)} == {
        AdaptiveGain(12.0, 4.0)
    }
    for bad in ("points@3:24", "points@1:2:3:4", "points@a:b"):
        with pytest.raises(ValueError, match="the gain after @"):
            parse_variant(bad)


def test_goal_depths():
    z = np.array([[1.0, 2.0, 3.0], [2.0, 2.0, 5.0]])
    np.testing.assert_array_equal(goal_depths("constant", z), [[2.0] * 3, [3.0] * 3])
    np.testing.assert_array_equal(goal_depths("estimated", z), z)
    with pytest.raises(ValueError, match="depth must be one of"):
        goal_depths("true", z)


@pytest.mark.parametrize("variant", variant_family(4), ids=str)
def test_every_variant_has_q_identity_at_zero_error_on_the_square(variant):
    np.testing.assert_allclose(_q(variant, SQUARE), np.eye(6), rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ["tahri6", "malis7"])
def test_zero_error_q_on_non_planar_targets(name):
    """Per-point variants: Q = I; one constant depth is a depth error of its own there."""
    target = get_target(name)
    uv, depth, _ = rb.goal_image(CAM, target)
    feature_sets = {}  # the sphere features choose their triangles once per set
    for v in variant_family(target.n_points):
        if v.features not in feature_sets:
            feats = rb.feature_factory(v.features, target)(CAM)
            L_fd = rb.true_interaction(feats, CAM, uv, depth)
            feature_sets[v.features] = feats, L_fd
        feats, L_fd = feature_sets[v.features]
        L_true = feats.interaction(uv, depth)  # the exact model: the truth's own matrix
        P_hat = np.linalg.pinv(feats.interaction(uv, v.goal_depths(depth)))
        Q = rb.closed_loop_matrix(feats, CAM, uv, depth, v.goal_depths(depth))
        np.testing.assert_allclose(Q, P_hat @ L_fd, atol=1e-12)
        if v.depth == "constant":
            assert np.abs(Q - np.eye(6)).max() > 0.1
        else:
            np.testing.assert_allclose(P_hat @ L_true, np.eye(6), rtol=0, atol=1e-9)
            np.testing.assert_allclose(Q, np.eye(6), atol=1e-7)  # finite differences of L


def test_constant_depth_cancels_the_squares_depth_distribution_error():
    """Z_hat_i = Z (1 + e d_i) with d = (+1, -1, -1, +1): the mean depth is exact."""
    uv, depth, _ = rb.goal_image(CAM, SQUARE)
    _, d = rb.critical_depth_error(rb.feature_factory("points")(CAM), CAM, uv, depth)
    np.testing.assert_allclose(np.abs(d), 1.0)
    assert d.sum() == 0  # the maps' direction is such a zero-sum vertex
    for focal in (-0.4, 0.0, 0.3):
        model = rb.nominal_model(CAM, depth, {"focal": focal})
        for features in ("points", "sdelta", "it"):
            constant, per_point = Variant(features, "current", "constant"), Variant(features)
            q0 = _q(constant, SQUARE, model.camera, depth)
            q0_pp = _q(per_point, SQUARE, model.camera, depth)
            for e in (-0.4, -0.1, 0.2, 0.4):
                z_hat = depth * (1 + e * D_SQUARE)
                q = _q(constant, SQUARE, model.camera, z_hat)
                np.testing.assert_allclose(q, q0, rtol=0, atol=1e-12)
                moved = np.abs(_q(per_point, SQUARE, model.camera, z_hat) - q0_pp).max()
                assert moved > 0.05, (features, focal, e, moved)


def test_current_desired_mean_share_q_but_not_the_loop():
    """Q agrees with the actual law's linearisation; away from the goal the laws differ."""
    target = get_target("malis7")
    uv, depth, _ = rb.goal_image(CAM, target)
    model = rb.nominal_model(CAM, depth, {"focal": 0.25, "pp": 8.0, "depth": 0.1})
    z_hat = model.depth_hat * (1 + np.array([0.1, -0.2, 0.05, 0.0, 0.15, -0.1, 0.2]))
    qs = {}
    for v in select_variants("points/*/*,invariant/*/estimated", target.n_points):
        J = linearized_closed_loop(v, CAM, model.camera, target, z_hat)
        qs[v] = _q(v, target, model.camera, z_hat)
        assert np.abs(J - qs[v]).max() < 1e-6 * max(1.0, np.abs(qs[v]).max()), v
    for v in qs:
        same = [w for w in qs if w.local_class == v.local_class]
        for w in same:
            np.testing.assert_allclose(qs[w], qs[v], atol=1e-9)
    assert np.abs(qs[Variant("points", "current", "constant")] - qs[Variant("points")]).max() > 0.1
    # 5 cm and 0.1 rad off the goal the three interactions give three twists
    from vsgym.geometry import invert, pose_from_rotvec, transform_points

    T = target.desired_pose @ pose_from_rotvec([0.0, 0.1, 0.05], [0.05, 0.0, -0.05])
    uv_now = CAM.project(transform_points(invert(T), target.points))[0]
    twists = [
        Variant("points", i, "desired").controller(model.camera, uv, z_hat).twist(uv_now)[0]
        for i in ("current", "desired", "mean")
    ]
    assert min(np.abs(a - b).max() for a, b in [twists[:2], twists[1:], twists[::2]]) > 1e-3


def test_maps_of_variants():
    x, y = rb.parse_axis("focal:-0.6:0.6"), rb.parse_axis("depthdist:-0.4:0.4")
    plain = rb.robustness_map("points", CAM, SQUARE, x, y, grid=5)
    desired = rb.robustness_map(parse_variant("points/current/desired"), CAM, SQUARE, x, y, grid=5)
    # a bare feature set is the historical map: nominal depths, current L_hat in the loop
    for key in ("margin", "bauer_fike", "q_distance", "converged", "iterations", "direction"):
        np.testing.assert_array_equal(getattr(plain, key), getattr(desired, key))
    assert desired.features == "points/current/desired" and plain.features == "points"
    constant = rb.robustness_map(
        Variant("points", "current", "constant"), CAM, SQUARE, x, y, grid=5
    )
    np.testing.assert_array_equal(constant.direction, plain.direction)
    # its own region: every row is the zero-error row, and the loop converges everywhere
    np.testing.assert_allclose(constant.margin, np.broadcast_to(constant.margin[2], (5, 5)))
    assert constant.eig_stable.all() and constant.converged.all()
    assert not plain.eig_stable.all() and not plain.converged.all()
    assert constant.certified.sum() > plain.certified.sum()
    # a given direction is used as is (other controllers' maps on the same cells)
    flipped = rb.robustness_map(
        Variant("points", "current", "desired"), CAM, SQUARE, x, y, grid=3,
        direction=-plain.direction, empirical=False,
    )  # fmt: skip
    np.testing.assert_array_equal(flipped.direction, -plain.direction)
    with pytest.raises(ValueError, match="direction"):
        rb.robustness_map(Variant("points"), CAM, SQUARE, x, y, grid=3, direction=[1.0, 1.0])


def test_study_robustness_takes_a_variant(tmp_path, capsys):
    import json

    from vsgym.cli import main

    argv = ["study", "robustness", "--target", "square", "--grid", "3", "--no-empirical"]
    argv += ["--x", "focal:-0.5:0.5", "--y", "depthdist:-0.4:0.4"]
    docs = {}
    for controller in ("points", "points/current/desired", "points/mean/constant"):
        js = tmp_path / f"{controller.replace('/', '-')}.json"
        assert main([*argv, "--controller", controller, "--json", str(js)]) == 0
        docs[controller] = json.loads(js.read_text())
    assert "robustness of 'points/mean/constant'" in capsys.readouterr().out
    assert docs["points"]["grids"] == docs["points/current/desired"]["grids"]
    assert docs["points"]["variant"]["name"] == "points/current/desired"
    const = docs["points/mean/constant"]
    assert const["variant"]["local_class"] == "points/constant"
    assert const["fractions"]["eig_stable"] == 1.0 > docs["points"]["fractions"]["eig_stable"]
    for bad in (["--controller", "points/now/desired"], ["--controller", "points/mean/constant",
                                                         "--claims"]):  # fmt: skip
        with pytest.raises(SystemExit) as exc:
            main([*argv, *bad])
        assert exc.value.code == 2


def test_every_variant_has_q_identity_at_zero_error_on_a_unified_camera():
    """The fisheye's depths are ranges (norms): equal on the square, so even one constant
    depth is exact there; per-point variants are exact on tahri6 too."""
    from vsgym.cameras import UnifiedCamera

    cam = UnifiedCamera(500, 320, 240, 640, 480, 1.71)
    for target in (SQUARE, get_target("tahri6")):
        uv, depth, _ = rb.goal_image(cam, target)
        sets = {}  # Q = L_hat^+ L with L by finite differences, once per feature set
        for v in variant_family(target.n_points):
            if v.depth == "constant" and target is not SQUARE:
                continue  # a depth-distribution error of its own (see the non-planar test)
            if v.features not in sets:
                feats = rb.feature_factory(v.features, target)(cam)
                sets[v.features] = feats, rb.true_interaction(feats, cam, uv, depth)
            feats, L = sets[v.features]
            Q = np.linalg.pinv(feats.interaction(uv, v.goal_depths(depth))) @ L
            np.testing.assert_allclose(Q, np.eye(6), atol=1e-6, err_msg=f"{target.name} {v}")


def test_each_variants_map_is_exact_at_its_nominal_cell():
    """The robustness module's own maps, one per local class: at zero error eig(Q) = 1,
    ||Q - I|| = 0 and the Bauer-Fike test certifies the cell."""
    x, y = rb.parse_axis("focal:0:0.4"), rb.parse_axis("depthdist:0:0.4")
    seen = {}
    for v in variant_family(4):
        seen.setdefault(v.local_class, v)
    assert len(seen) == 6  # (points, sdelta, it) x (per-point, constant)
    for v in seen.values():
        m = rb.robustness_map(v, CAM, SQUARE, x, y, grid=2, empirical=False)
        iy, ix = m.nominal_index()
        assert m.margin[iy, ix] == pytest.approx(1.0, abs=1e-6), v
        assert m.q_distance[iy, ix] == pytest.approx(0.0, abs=1e-6), v
        assert m.certified[iy, ix], v


def test_an_unbalanced_depth_direction_is_seen_by_the_constant_depth():
    """The worst direction is balanced on the square (and nearly so on tahri6), so one
    constant depth is blind to it; min_imbalance picks the worst vertex that is not."""
    for target in (SQUARE, get_target("tahri6")):
        uv, depth, _ = rb.goal_image(CAM, target)
        feats = rb.feature_factory("points")(CAM)
        e0, d0 = rb.critical_depth_error(feats, CAM, uv, depth)
        e1, d1 = rb.critical_depth_error(feats, CAM, uv, depth, min_imbalance=0.25)
        assert abs(depth @ d0) / depth.sum() < 0.02  # (nearly) zero-sum
        assert abs(depth @ d1) / depth.sum() >= 0.25 and np.allclose(np.abs(d1), 1.0)
        assert e1 >= e0  # the worst over fewer directions is no worse
    x, y = rb.parse_axis("focal:-0.4:0.4"), rb.parse_axis("depthdist:-0.4:0.4")
    const = Variant("points", "current", "constant")
    blind = rb.robustness_map(const, CAM, SQUARE, x, y, grid=3, empirical=False)
    seen = rb.robustness_map(const, CAM, SQUARE, x, y, grid=3, empirical=False,
                             min_imbalance=0.25)  # fmt: skip
    np.testing.assert_allclose(blind.margin, np.broadcast_to(blind.margin[1], (3, 3)))
    assert np.abs(seen.margin - seen.margin[1]).max() > 0.05
    with pytest.raises(ValueError, match=r"min_imbalance must be in \[0, 1\]"):
        rb.worst_depth_direction(rb.feature_factory("points")(CAM), CAM, uv, depth, 0.1,
                                 min_imbalance=1.5)  # fmt: skip
