"""Rasteriser unit tests on hand-built meshes: texture mapping, depth, occlusion, clipping."""

from __future__ import annotations

import numpy as np
import pytest

from edgeis.camera import CameraIntrinsics
from edgeis.datasets.synthetic.render import Layer, Renderer
from edgeis.datasets.synthetic.shapes import Mesh, box, quad, room

K = CameraIntrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)


def coordinate_texture(size: int = 256) -> np.ndarray:
    """B = texel column, G = texel row, R = 0: a texture whose colour says where it was sampled."""
    ys, xs = np.mgrid[0:size, 0:size]
    return np.stack([xs, ys, np.zeros_like(xs)], axis=-1).astype(np.uint8)


def frontal_quad(z: float, width: float = 1.0, texture=None) -> Mesh:
    """A width x width square at depth z facing the camera (camera frame = mesh frame)."""
    tex = coordinate_texture() if texture is None else texture
    return Mesh([quad([0, 0, z], [0, 0, -1], [1, 0, 0], width, width, tex)])


def pixel_rays(xs, ys) -> np.ndarray:
    """(N, 3) camera-frame rays with z = 1 through pixel centres."""
    return np.stack([(xs - K.cx) / K.fx, (ys - K.cy) / K.fy, np.ones(len(xs))], axis=1)


def test_frontal_quad_texture_coordinates_and_depth():
    result = Renderer(K).render([Layer(frontal_quad(2.0), np.eye(4), label=3)])
    mask = result.labels == 3
    ys, xs = np.nonzero(mask)
    # 1 m at 2 m is 262.5 px wide; the rasteriser covers at most one extra pixel per side.
    assert 262 <= xs.max() - xs.min() + 1 <= 265
    assert 262 <= ys.max() - ys.min() + 1 <= 265
    np.testing.assert_allclose(result.depth()[mask], 2.0, rtol=1e-6)
    # Texel expected at each pixel centre: plane point (x, y) in metres -> (x + 0.5) * 256 - 0.5.
    inner = mask.copy()
    inner[:, : xs.min() + 3] = inner[:, xs.max() - 2 :] = False
    inner[: ys.min() + 3] = inner[ys.max() - 2 :] = False
    ys, xs = np.nonzero(inner)
    rays = pixel_rays(xs, ys) * 2.0
    expected_col = (rays[:, 0] + 0.5) * 256 - 0.5
    expected_row = (rays[:, 1] + 0.5) * 256 - 0.5
    image = result.image.astype(float)
    assert np.abs(image[ys, xs, 0] - expected_col).max() <= 1.0
    assert np.abs(image[ys, xs, 1] - expected_row).max() <= 1.0


def test_texture_reads_unmirrored_from_the_viewing_side():
    # Camera looking along +x at a wall whose normal points back at it (-x).
    T_cm = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], float)  # world z up
    wall = Mesh([quad([3, 0, 0], [-1, 0, 0], [0, -1, 0], 1.0, 1.0, coordinate_texture())])
    result = Renderer(K).render([Layer(wall, T_cm, label=1)])
    row = result.image[240, 250:390, 0].astype(int)  # texel column along the image row
    assert (np.diff(row) >= 0).all() and row[-1] - row[0] > 100  # left to right, not mirrored
    col = result.image[170:310, 320, 1].astype(int)
    assert (np.diff(col) >= 0).all() and col[-1] - col[0] > 100  # top to bottom


def test_nearer_face_occludes_regardless_of_draw_order():
    near, far = frontal_quad(2.0, 0.5), frontal_quad(4.0, 2.0)
    for order in ((near, far), (far, near)):
        layers = [Layer(m, np.eye(4), label=1 if m is near else 2) for m in order]
        result = Renderer(K).render(layers)
        assert result.labels[240, 320] == 1
        assert result.labels[240, 320 + 100] == 2  # outside the near square (65 px half-width)
        assert result.depth()[240, 320] == pytest.approx(2.0, rel=1e-6)


def test_back_faces_and_faces_behind_the_camera_are_not_drawn():
    behind = frontal_quad(-2.0)
    facing_away = Mesh([quad([0, 0, 2.0], [0, 0, 1], [1, 0, 0], 1.0, 1.0, coordinate_texture())])
    result = Renderer(K).render([Layer(behind, np.eye(4), 1), Layer(facing_away, np.eye(4), 2)])
    assert not result.labels.any()
    assert np.isinf(result.depth()).all()


def test_floor_extending_behind_the_camera_is_clipped_and_has_exact_depth():
    # Floor z_world = 0 under a camera 1.5 m up looking along +x, pitched 20 degrees down.
    pitch = np.radians(-20)
    forward = np.array([np.cos(pitch), 0, np.sin(pitch)])
    right = np.array([0.0, -1.0, 0.0])
    down = np.cross(forward, right)
    R_wc = np.column_stack([right, down, forward])
    T_cw = np.eye(4)
    T_cw[:3, :3] = R_wc.T
    T_cw[:3, 3] = -R_wc.T @ np.array([0, 0, 1.5])
    floor = Mesh([quad([0, 0, 0], [0, 0, 1], [1, 0, 0], 40.0, 40.0, coordinate_texture())])
    result = Renderer(K).render([Layer(floor, T_cw, label=1, depth_test=False)])
    ys, xs = np.nonzero(result.labels == 1)
    rays_w = pixel_rays(xs, ys) @ R_wc.T
    below = rays_w[:, 2] < 0
    assert below.all()  # nothing drawn above the horizon (the floor behind the camera is cut off)
    z = 1.5 / -rays_w[:, 2]  # ray parameter at the floor = depth, since the rays have z_cam = 1
    rel = np.abs(result.depth()[ys, xs] - z) / z
    assert np.median(rel) < 1e-6 and rel.max() < 1e-3
    # Every pixel whose ray hits the floor inside the square is covered.
    all_x, all_y = np.mgrid[0:640, 0:480].reshape(2, -1)
    rays = pixel_rays(all_x, all_y) @ R_wc.T
    with np.errstate(divide="ignore"):
        t = np.where(rays[:, 2] < 0, 1.5 / -rays[:, 2], np.inf)
    hit = np.isfinite(t) & (np.abs(rays[:, :2] * t[:, None]).max(axis=1) < 19.0)
    assert hit.sum() > 100_000
    assert (result.labels[all_y[hit], all_x[hit]] == 1).all()


def test_room_covers_every_pixel_without_depth_test():
    def flat(w, h):
        return np.full((16, 16, 3), 128, np.uint8)

    mesh = room((-5, 5), (-4, 4), 3.0, flat, flat, flat)
    for yaw in np.linspace(0, 2 * np.pi, 7):
        c, s = np.cos(yaw), np.sin(yaw)
        R_wc = np.column_stack([[s, -c, 0], [0, 0, -1], [c, s, 0]])
        T_cw = np.eye(4)
        T_cw[:3, :3] = R_wc.T
        T_cw[:3, 3] = -R_wc.T @ np.array([1.0, 0.5, 1.6])
        result = Renderer(K).render([Layer(mesh, T_cw, depth_test=False, depth_bands=(4.0, 8.0))])
        assert np.isfinite(result.depth()).all()
        assert (result.image == 128).all()


def test_box_silhouette_matches_projected_corners():
    mesh = box((1.0, 1.0, 1.0), lambda w, h: coordinate_texture(64))
    T_cm = np.eye(4)
    T_cm[:3, 3] = [0.0, 0.5, 4.0]  # box z in [0, 1] -> camera y in [-0.5, 0.5]
    T_cm[:3, :3] = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)  # box z up -> camera -y
    result = Renderer(K).render([Layer(mesh, T_cm, label=1)])
    xs = np.nonzero(result.labels == 1)[1]
    # Nearest face at z = 3.5: x in [-0.5, 0.5] -> pixels 319.5 +- 75.
    assert xs.min() == pytest.approx(319.5 - 75, abs=1.0)
    assert xs.max() == pytest.approx(319.5 + 75, abs=1.0)
    assert result.depth()[240, 320] == pytest.approx(3.5, rel=1e-5)


def test_render_benchmark_times_every_frame_of_every_pass(monkeypatch):
    from edgeis.bench import render as bench_render
    from edgeis.datasets import SyntheticSource

    rendered: list[int] = []
    frame = SyntheticSource.frame

    def counting(self, index):
        rendered.append(index)
        return frame(self, index)

    monkeypatch.setattr(SyntheticSource, "frame", counting)
    result = bench_render.time_preset("easy", frames=3, motion="slow", seed=0, repeat=2)
    assert len(rendered) == 3 + 3 * 2  # warm-up of the (up to 5) frames, then 2 passes of 3
    assert result["objects"] == len(SyntheticSource("easy", seed=0, motion="slow").scene.objects)
    assert 0 < result["median_ms"] <= result["p90_ms"] <= result["max_ms"]
    assert result["setup_s"] > 0 and result["cpu_median_ms"] >= 0
