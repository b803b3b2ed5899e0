"""Sphere features of Tahri 2010: finite differences, rotation invariance, depth scaling."""

import itertools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vsgym.cameras import PinholeCamera, UnifiedCamera
from vsgym.controllers import IBVS, make_features
from vsgym.controllers.finite_difference import interaction_error, numerical_interaction
from vsgym.controllers.sphere import (
    SphereFeatures,
    invariant_i1,
    make_sphere_features,
    select_triangles,
    sphere_point_interaction,
    triangle_area,
    wrap_angle,
)
from vsgym.geometry import invert, pose_from_rotvec, transform_points
from vsgym.targets import get_target

TOL = 1e-5
CAMERAS = {
    "pinhole": PinholeCamera(800, 400, 400, 800, 800),
    "unified": UnifiedCamera(500, 300, 300, 600, 600, 1.71),
}


def views(target, n, seed, tilt=0.3):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        T = target.desired_pose @ pose_from_rotvec(
            rng.uniform(-tilt, tilt, 3), rng.normal(0, 0.15, 3)
        )
        yield transform_points(invert(T), target.points)


def unit(X):
    return X / np.linalg.norm(X, axis=-1, keepdims=True)


def test_sphere_point_interaction_eq9():
    for X in views(get_target("tahri6"), 3, seed=0):
        L = sphere_point_interaction(unit(X), np.linalg.norm(X, axis=1))
        L_num = numerical_interaction(lambda Y: unit(Y).ravel(), X)
        assert interaction_error(L.reshape(-1, 6), L_num) < TOL


@pytest.mark.parametrize("target", ["square", "tahri6", "tahri4", "malis7"])
def test_delta_and_i1_gradients(target):
    tgt = get_target(target)
    tri = np.array(list(itertools.combinations(range(tgt.n_points), 3)))
    X = next(views(tgt, 1, seed=1))
    r = np.linalg.norm(X, axis=1)
    Ls = sphere_point_interaction(unit(X), r)
    for fn in (triangle_area, invariant_i1):
        q, grad = fn(unit(X), tri)
        L = np.einsum("tkc,tkcj->tj", grad, Ls[tri])
        L_num = numerical_interaction(lambda Y, fn=fn: fn(unit(Y), tri)[0], X)
        assert interaction_error(L, L_num) < TOL
        # rotation invariance: no rotational columns, same values after a rotation
        np.testing.assert_allclose(L[:, 3:], 0, atol=1e-12)
        R = Rotation.from_rotvec([0.4, -0.9, 1.3]).as_matrix()
        np.testing.assert_allclose(fn(unit(X) @ R.T, tri)[0], q, rtol=1e-12)


def test_printed_eq5_is_not_a_rotation_invariant():
    """Eq. (5) as extracted changes under rotation; its sign-corrected form does not."""
    X = unit(next(views(get_target("tahri6"), 1, seed=2)))

    def printed(s):
        m = lambda i, j, k: np.sum(s[:, 0] ** i * s[:, 1] ** j * s[:, 2] ** k)  # noqa: E731
        return (
            m(2, 0, 0) * m(0, 2, 0)
            - m(2, 0, 0) * m(0, 0, 2)
            + m(1, 1, 0) ** 2
            + m(1, 0, 1) ** 2
            - m(0, 2, 0) * m(0, 0, 2)
            + m(0, 1, 1) ** 2
        )

    def corrected(s):
        m = lambda i, j, k: np.sum(s[:, 0] ** i * s[:, 1] ** j * s[:, 2] ** k)  # noqa: E731
        return (
            m(2, 0, 0) * m(0, 2, 0)
            + m(2, 0, 0) * m(0, 0, 2)
            + m(0, 2, 0) * m(0, 0, 2)
            - m(1, 1, 0) ** 2
            - m(1, 0, 1) ** 2
            - m(0, 1, 1) ** 2
        )

    R = Rotation.from_rotvec([0.3, 0.5, -0.2]).as_matrix()
    assert abs(printed(X @ R.T) - printed(X)) > 1e-3
    assert corrected(X @ R.T) == pytest.approx(corrected(X), rel=1e-12)
    assert corrected(X) > 0
    np.testing.assert_allclose(invariant_i1(X, np.arange(6)[None])[0][0], corrected(X), rtol=1e-12)


@pytest.mark.parametrize("camera", CAMERAS, ids=list(CAMERAS))
@pytest.mark.parametrize("name", ["sdelta", "sdelta-all", "it", "it-all"])
@pytest.mark.parametrize("target", ["square", "tahri6", "tahri4"])
def test_feature_set_interaction_matches_finite_differences(camera, name, target):
    cam, tgt = CAMERAS[camera], get_target(target)
    feats = make_features(name, cam, tgt)
    for X in views(tgt, 3, seed=3):
        uv, valid = cam.project(X)
        assert valid.all()
        L = feats.interaction(uv, cam.depth(X))
        s0 = feats.value(uv)
        # finite differences of the error (wrapped angles), relative to the current view
        L_num = numerical_interaction(
            lambda Y, s0=s0: feats.error(feats.value(cam.project(Y)[0]), s0), X
        )
        assert interaction_error(L, L_num) < TOL
        n_tr = len(feats.triangles)
        assert L.shape == (n_tr + 3, 6)
        np.testing.assert_allclose(L[:n_tr, 3:], 0, atol=1e-10)  # translation decoupled


def test_orientation_matches_eq35():
    """Eq. (35) of the paper for one segment, against our chain-rule row."""
    X = np.array([[0.1, -0.2, 1.1], [-0.3, 0.25, 0.9], [0.2, 0.3, 1.0], [0.0, 0.1, 1.2]])
    cam = PinholeCamera(800, 400, 400, 800, 800)
    uv, _ = cam.project(X)
    feats = SphereFeatures(cam, ((0, 1, 2), (0, 1, 3), (1, 2, 3)))
    s = unit(X)
    seg = np.array([[0, 1]])
    theta, grad = feats._orientation(s, seg)
    Ls = sphere_point_interaction(s, np.linalg.norm(X, axis=1))
    L = np.einsum("mkc,mkcj->mj", grad, Ls[seg])[0]
    (x1, y1), (x2, y2) = X[0, :2] / X[0, 2], X[1, :2] / X[1, 2]
    Z1, Z2 = X[0, 2], X[1, 2]
    d = np.hypot(x2 - x1, y2 - y1)
    t = theta[0]
    dz = 1 / Z2 - 1 / Z1
    eq35 = [
        np.sin(t) / d * dz,
        -np.cos(t) / d * dz,
        (x2 * y1 - x1 * y2) / d**2 * dz,
        (x1 * y1 * y2 + x2 * y1 * y2 - x2 * y1**2 - x1 * y2**2) / d**2,
        (x1 * y1 * x2 + x1 * x2 * y2 - y2 * x1**2 - y1 * x2**2) / d**2,
        -1.0,
    ]
    np.testing.assert_allclose(L, eq35, atol=1e-12)


@pytest.mark.parametrize("translation", ["sdelta", "it"])
def test_translation_features_scale_like_depth(translation):
    """Section III-A: s_delta and I_t ~ Z for a target far along the optical axis."""
    pts = get_target("square").points - [0, 0, 1.0]  # centred square
    feats = make_sphere_features(CAMERAS["pinhole"], get_target("square"), translation)
    for Z in (2.0, 4.0, 8.0):
        X1, X2 = pts + [0, 0, Z], pts + [0, 0, 2 * Z]
        f1 = feats.value(CAMERAS["pinhole"].project(X1)[0])[:4]
        f2 = feats.value(CAMERAS["pinhole"].project(X2)[0])[:4]
        # the approximation's error is of the order (size / Z)^2
        np.testing.assert_allclose(f2 / f1, 2.0, rtol=(0.6 / Z) ** 2)


def test_rotation_leaves_translation_features_unchanged():
    cam = CAMERAS["unified"]
    tgt = get_target("tahri6")
    feats = make_features("sdelta", cam, tgt)
    X = next(views(tgt, 1, seed=5))
    R = Rotation.from_rotvec([0.2, -0.1, 2.5]).as_matrix()
    f0 = feats.value(cam.project(X)[0])[:4]
    f1 = feats.value(cam.project(X @ R.T)[0])[:4]
    np.testing.assert_allclose(f1, f0, rtol=1e-11)


def test_angle_error_is_wrapped():
    cam = CAMERAS["pinhole"]
    tgt = get_target("square")
    feats = make_features("sdelta", cam, tgt)
    X = transform_points(invert(tgt.desired_pose), tgt.points)
    uv, _ = cam.project(X)
    s_star = feats.value(uv)
    for angle in (0.3, 3.0, -3.0, np.pi - 1e-3):
        R = Rotation.from_rotvec([0, 0, angle]).as_matrix()
        e = feats.error(feats.value(cam.project(X @ R.T)[0]), s_star)
        # the image turns by +angle about z: every segment turns by +angle
        assert e[-1] == pytest.approx(wrap_angle(angle), abs=1e-9)
    assert wrap_angle(np.pi) == pytest.approx(-np.pi)


def test_triangle_selection():
    tgt = get_target("tahri6")
    X = transform_points(invert(tgt.desired_pose), tgt.points)
    tris = select_triangles(X)
    assert len(tris) == 4 and len(set(tris)) == 4
    assert make_features("sdelta", CAMERAS["pinhole"], tgt).triangles == tris
    s = unit(X)
    c = np.array([s[list(t)].mean(0) for t in tris])
    assert np.linalg.svd(c - c.mean(0), compute_uv=False)[1] > 1e-2 * np.linalg.norm(c)
    # the chosen set is better conditioned than any other 4 triangles
    feats = SphereFeatures(CAMERAS["pinhole"], tris)
    uv = CAMERAS["pinhole"].project(X)[0]

    def ratio(triangles):
        Lv = SphereFeatures(CAMERAS["pinhole"], triangles).interaction(uv, X[:, 2])[:4, :3]
        sv = np.linalg.svd(Lv, compute_uv=False)
        return sv[-1] / sv[0]

    rng = np.random.default_rng(0)
    all_tris = list(itertools.combinations(range(6), 3))
    for _ in range(50):
        other = tuple(all_tris[i] for i in rng.choice(len(all_tris), 4, replace=False))
        assert ratio(other) <= ratio(feats.triangles) + 1e-12
    # invariant to a rotation of the view
    R = Rotation.from_rotvec([0.3, 0.2, 1.0]).as_matrix()
    assert select_triangles(X @ R.T) == tris
    assert len(make_features("sdelta", CAMERAS["pinhole"], get_target("square")).triangles) == 4
    assert len(make_features("sdelta-all", CAMERAS["pinhole"], tgt).triangles) == 20


def _one_by_one(X, n, translation):
    """The selection's definition, scored set by set (the batched one must agree)."""
    from vsgym.controllers.sphere import _translation_invariants

    r = np.linalg.norm(X, axis=1)
    s = X / r[:, None]
    tri = np.array(list(itertools.combinations(range(len(X)), 3)))
    f, grad = _translation_invariants(s, tri, translation)
    Lv = np.einsum("tkc,tkcj->tj", grad, sphere_point_interaction(s, r)[tri])[:, :3]
    best, best_ratio = None, -1.0
    for combo in itertools.combinations(range(len(tri)), n):
        idx = list(combo)
        if not np.all(np.isfinite(f[idx])):
            continue
        c = s[tri[idx]].mean(axis=1)
        sv_c = np.linalg.svd(c - c.mean(axis=0), compute_uv=False)
        if sv_c[1] <= 1e-2 * sv_c[0]:
            continue
        sv = np.linalg.svd(Lv[idx], compute_uv=False)
        if sv[-1] / sv[0] > best_ratio:
            best, best_ratio = combo, sv[-1] / sv[0]
    return None if best is None else tuple(tuple(int(v) for v in tri[i]) for i in best)


def test_triangle_selection_in_batches_equals_one_by_one(monkeypatch):
    import vsgym.controllers.sphere as sphere

    monkeypatch.setattr(sphere, "_COMBINATIONS_PER_BATCH", 7)  # many batches, a short last
    sphere._select_triangles.cache_clear()
    rng = np.random.default_rng(3)
    for k in range(12):
        X = rng.normal(size=(int(rng.integers(4, 7)), 3)) * 0.1 + [0, 0, 0.5]
        if k % 3 == 0:
            X[:, 2] = 0.5  # planar and fronto-parallel: ties between sets
        if k % 4 == 1:
            X[1] = X[0]  # a repeated point: degenerate triangles, skipped
        for translation, n in (("sdelta", 4), ("it", 3)):
            expected = _one_by_one(X, n, translation)
            if expected is None:  # too few good triangles among the points
                with pytest.raises(ValueError, match="no set of non-degenerate triangles"):
                    select_triangles(X, n, translation)
            else:
                assert select_triangles(X, n, translation) == expected
    X = transform_points(invert(get_target("tahri6").desired_pose), get_target("tahri6").points)
    before = sphere._select_triangles.cache_info().hits
    assert select_triangles(X) == select_triangles(X.copy()) == _one_by_one(X, 4, "sdelta")
    assert sphere._select_triangles.cache_info().hits == before + 1  # the same points: reused


def test_bad_inputs():
    cam = CAMERAS["pinhole"]
    with pytest.raises(ValueError, match="need the target"):
        make_features("sdelta", cam)
    with pytest.raises(ValueError, match="translation must be one of"):
        SphereFeatures(cam, ((0, 1, 2), (0, 1, 3), (1, 2, 3)), translation="area")
    with pytest.raises(ValueError, match="N >= 4"):
        select_triangles(np.eye(3))
    feats = make_features("sdelta", cam, get_target("square"))
    with pytest.raises(ValueError, match="the triangles need 4"):
        feats.value(np.zeros((3, 2)))
    # a degenerate view gives NaN for that view only, and a NaN twist for that run
    good = cam.project(
        transform_points(invert(get_target("square").desired_pose), get_target("square").points)
    )[0]
    repeated = np.array([[100.0, 400], [100, 400], [300, 400], [400, 300]])
    values = feats.value(np.stack([good, repeated]))
    assert np.isfinite(values[0]).all() and np.isnan(values[1, :4]).any()
    ctrl = IBVS(feats, good, np.ones(4), depth="desired")
    v, _ = ctrl.twist(np.stack([good, repeated]))
    assert np.isfinite(v[0]).all() and np.isnan(v[1]).all()


@pytest.mark.parametrize("camera", CAMERAS, ids=list(CAMERAS))
@pytest.mark.parametrize("name", ["sdelta", "it-all"])
def test_batched_value_and_interaction_equal_the_chain_rule_view_by_view(camera, name):
    """The one-pass batched kernel against eq. (9)'s (N, 3, 6) matrices, one view at a time."""
    cam, tgt = CAMERAS[camera], get_target("tahri6")
    feats = make_features(name, cam, tgt)
    X = np.stack(list(views(tgt, 6, seed=5))).reshape(2, 3, tgt.n_points, 3)
    uv, _ = cam.project(X)
    value, L = feats.value_and_interaction(uv, cam.depth(X))
    assert value.shape[:2] == L.shape[:2] == (2, 3)
    seg = np.array(list(itertools.combinations(range(tgt.n_points), 2)))
    tri = np.array(feats.triangles)
    for i, j in itertools.product(range(2), range(3)):
        s = unit(X[i, j])
        Ls = sphere_point_interaction(s, np.linalg.norm(X[i, j], axis=-1))
        q, g = (triangle_area if feats.translation == "sdelta" else invariant_i1)(s, tri)
        L_tr = np.einsum("tkc,tkcj->tj", (-0.5 * q**-1.5)[:, None, None] * g, Ls[tri])
        _, g_th = feats._orientation(s, seg)
        L_th = np.einsum("mkc,mkcj->mj", g_th, Ls[seg]).mean(axis=0)
        L_ref = np.concatenate([L_tr, Ls[:, :2].mean(axis=0), L_th[None]])
        np.testing.assert_allclose(L[i, j], L_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(value[i, j], feats.value(uv[i, j]))
        L_one = feats.interaction(uv[i, j], cam.depth(X[i, j]))  # sums may group otherwise
        np.testing.assert_allclose(L[i, j], L_one, rtol=1e-13, atol=1e-15)


def test_a_degenerate_view_is_nan_in_its_run_only():
    cam, tgt = CAMERAS["unified"], get_target("square")
    feats = make_features("sdelta", cam, tgt)
    X = np.stack(list(views(tgt, 3, seed=6)))
    X[1, 0] = [0.3, 0.2, -0.05]  # point 0 of view 1 behind the perspective plane, in view
    uv, valid = cam.project(X)
    assert valid.all()
    value, L = feats.value_and_interaction(uv, cam.depth(X))
    assert np.isfinite(L[[0, 2]]).all() and np.isfinite(value[[0, 2]]).all()
    assert np.isnan(L[1, -1]).all()  # the orientation row
    assert np.isfinite(L[1, :-1]).all()  # translation and centroid rows still defined
