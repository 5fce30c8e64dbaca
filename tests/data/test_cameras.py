"""Camera models: rays and projections invert each other; undistortion maps onto the pinhole K."""

import numpy as np

from geoadapt.data.cameras import C3VD_CAMERA, KannalaBrandtCamera, pinhole_matrix


def _pixels(camera, count=50, margin=0.2):
    rng = np.random.default_rng(0)
    return np.stack([rng.uniform(margin * camera.width, (1 - margin) * camera.width, count),
                     rng.uniform(margin * camera.height, (1 - margin) * camera.height, count)], -1)


def test_scaramuzza_rays_follow_the_documented_model_and_invert():
    uv = _pixels(C3VD_CAMERA)
    rays = C3VD_CAMERA.unproject(uv)
    assert np.allclose(rays[:, 2], 1.0)
    # By hand for one pixel: undo the stretch, then divide by the polynomial.
    offset = uv[0] - [C3VD_CAMERA.cx, C3VD_CAMERA.cy]
    sensor = np.linalg.solve([[C3VD_CAMERA.c, C3VD_CAMERA.d], [C3VD_CAMERA.e, 1.0]], offset)
    rho = np.linalg.norm(sensor)
    a0, a1, a2, a3, a4 = C3VD_CAMERA.poly
    np.testing.assert_allclose(rays[0, :2], sensor / (a0 + a1 * rho + a2 * rho ** 2 + a3 * rho ** 3 + a4 * rho ** 4))
    np.testing.assert_allclose(C3VD_CAMERA.project(rays * 37.0), uv, atol=1e-6)


def test_scaramuzza_undistortion_samples_where_the_pinhole_ray_projects():
    K = pinhole_matrix(C3VD_CAMERA.default_focal() / 10, 108, 135)  # a small target keeps the test fast
    undistort = C3VD_CAMERA.undistorter(K, 108, 135)
    v, u = np.mgrid[0:C3VD_CAMERA.height, 0:C3VD_CAMERA.width].astype(np.float32)
    source = np.stack([u, v, np.zeros_like(u)], -1)  # an image whose pixels hold their own coordinates
    remapped, _ = undistort(source, None)
    ray = np.array([(20 - K[0, 2]) / K[0, 0], (30 - K[1, 2]) / K[1, 1], 1.0])
    np.testing.assert_allclose(remapped[30, 20, :2], C3VD_CAMERA.project(ray), atol=1e-2)


def test_kannala_brandt_round_trip():
    camera = KannalaBrandtCamera(width=1440, height=1080, fx=717.69, fy=718.02, cx=734.73, cy=552.07,
                                 k=(-0.1, 0.01, -0.002, 0.0005))
    uv = _pixels(camera)
    np.testing.assert_allclose(camera.project(camera.unproject(uv) * 5.0), uv, atol=1e-3)
    # Near the centre the model is the pinhole.
    ray = camera.unproject(np.array([[camera.cx + 1.0, camera.cy]]))[0]
    np.testing.assert_allclose(ray[0] * camera.fx, 1.0, rtol=1e-3)
