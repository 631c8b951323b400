"""Which branch is under the cursor: an ID-colour pass drawn offscreen (thesis section 8).

Every branch is drawn in its own flat colour, the image is read back, and the pixel under
the cursor turns back into a branch index. The colour of index ``i`` encodes ``i + 1``
(R = (c // 65536) % 256, G = (c // 256) % 256, B = c % 256 with c = i + 1) on alpha 1, over
a clear colour of 0 with alpha 0: black or transparent is "nothing", never branch 0.

Branches are drawn as flat screen-facing quads built from the skeleton (at least a few
pixels wide, as wide as the tube where that is wider), or from the evaluated tube mesh's
triangles when they are at hand: plain triangles, no line smoothing to blend colours,
so the pass is exact on any GPU, including the headless llvmpipe one.

The view maths (rays, the drag plane) is plain numpy on the view and projection matrices,
so it is testable without a viewport.
"""
from __future__ import annotations

import numpy as np

MAX_ID = 256 ** 3 - 2  # c = i + 1 must fit in 24 bits and 0 is "nothing"


# -- ID colours ---------------------------------------------------------------------------
def encode_ids(indices) -> np.ndarray:
    """(m,) indices -> (m, 4) float32 RGBA in [0, 1] that an RGBA8 target stores exactly."""
    indices = np.asarray(indices, dtype=np.int64).reshape(-1)
    if indices.size and (indices.min() < 0 or indices.max() > MAX_ID):
        raise ValueError(f"ID colours hold indices 0..{MAX_ID}")
    code = indices + 1
    rgba = np.empty((len(code), 4), np.float32)
    rgba[:, 0] = (code // 65536) % 256
    rgba[:, 1] = (code // 256) % 256
    rgba[:, 2] = code % 256
    rgba[:, :3] /= 255.0
    rgba[:, 3] = 1.0
    return rgba


def decode_codes(rgba_bytes) -> np.ndarray:
    """(..., 4) uint8 pixels -> (...) int64 indices, -1 where nothing was drawn."""
    px = np.asarray(rgba_bytes).astype(np.int64)
    code = px[..., 0] * 65536 + px[..., 1] * 256 + px[..., 2]
    return np.where((px[..., 3] == 0) | (code == 0), -1, code - 1)


def decode_id(rgba):
    """One pixel, RGB or RGBA bytes (0..255) -> the branch index, or None for background."""
    px = np.asarray(rgba, dtype=np.int64).reshape(-1)
    if px.size == 3:
        px = np.append(px, 255)
    if px.size != 4:
        raise ValueError("a pixel is 3 or 4 byte values")
    index = int(decode_codes(px))
    return None if index < 0 else index


# -- the view -------------------------------------------------------------------------------
class ViewProjection:
    """A view as matrices: ``model`` (object -> world, identity by default), ``view``
    (world -> eye), ``projection`` (eye -> clip), the region size in pixels. Points, rays
    and planes are in the model's (object's) space, so a moved, turned or scaled tree is
    picked and dragged in its own coordinates. Pixel coordinates start bottom-left, as
    Blender's region coordinates and the framebuffer do."""

    def __init__(self, view, projection, width, height, model=None):
        self.view = np.asarray(view, dtype=np.float64).reshape(4, 4)
        self.projection = np.asarray(projection, dtype=np.float64).reshape(4, 4)
        self.model = np.eye(4) if model is None else np.asarray(model, dtype=np.float64).reshape(4, 4)
        self.width, self.height = int(width), int(height)
        if self.width < 1 or self.height < 1:
            raise ValueError("the view needs a size of at least one pixel")
        if not np.all(np.isfinite(self.model)) or abs(np.linalg.det(self.model[:3, :3])) < 1e-12:
            raise ValueError("the object's transform is degenerate (zero scale?)")
        self.matrix = self.projection @ self.view @ self.model
        self.inverse = np.linalg.inv(self.matrix)
        self.view_inverse = np.linalg.inv(self.view)

    @classmethod
    def from_region(cls, region, rv3d, model=None):
        """The 3D viewport's current view (``context.region``, ``context.region_data``),
        seen from the space of an object whose ``matrix_world`` is ``model``."""
        return cls(np.array(rv3d.view_matrix), np.array(rv3d.window_matrix), region.width, region.height,
                   None if model is None else np.array(model))

    def in_object(self, model) -> "ViewProjection":
        """The same view seen from an object's space (``model`` = its matrix_world)."""
        return ViewProjection(self.view, self.projection, self.width, self.height, model)

    @property
    def scale(self) -> float:
        """The model's mean scale (object lengths -> world lengths)."""
        return float(abs(np.linalg.det(self.model[:3, :3])) ** (1.0 / 3.0))

    @classmethod
    def look_at(cls, eye, target, up=(0.0, 0.0, 1.0), fov=0.8, width=64, height=64, near=0.1, far=100.0):
        """A perspective camera at ``eye`` looking at ``target`` (vertical field of view in radians)."""
        eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
        back = eye - target
        back /= np.linalg.norm(back)
        right = np.cross(up, back)
        right /= np.linalg.norm(right)
        true_up = np.cross(back, right)
        view = np.eye(4)
        view[0, :3], view[1, :3], view[2, :3] = right, true_up, back
        view[:3, 3] = -view[:3, :3] @ eye
        f = 1.0 / np.tan(0.5 * fov)
        proj = np.zeros((4, 4))
        proj[0, 0], proj[1, 1] = f * height / width, f
        proj[2, 2], proj[2, 3] = (far + near) / (near - far), 2.0 * far * near / (near - far)
        proj[3, 2] = -1.0
        return cls(view, proj, width, height)

    @property
    def is_perspective(self) -> bool:
        return self.projection[3, 3] == 0.0

    @property
    def forward(self) -> np.ndarray:
        """The normal of planes facing the viewer, unit length, in the model's space.

        In world space that is the view direction (the eye's -Z); a world normal n maps
        to M^T n in the model's space (normals transform with the inverse transpose).
        """
        f = self.model[:3, :3].T @ -self.view_inverse[:3, 2]
        return f / np.linalg.norm(f)

    def clip(self, points) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return points @ self.matrix[:3, :3].T + self.matrix[:3, 3]

    def clip4(self, points) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return points @ self.matrix[:, :3].T + self.matrix[:, 3]

    def to_pixels(self, points) -> np.ndarray:
        """(m, 3) world points -> (m, 2) pixel coordinates (NaN behind the eye)."""
        c = self.clip4(points)
        w = np.where(c[:, 3] > 1e-12, c[:, 3], np.nan)
        return np.stack([(c[:, 0] / w + 1.0) * 0.5 * self.width, (c[:, 1] / w + 1.0) * 0.5 * self.height], 1)

    def ray(self, x, y):
        """World-space origin and unit direction of the ray through pixel (x, y)."""
        ndc_x = 2.0 * x / self.width - 1.0
        ndc_y = 2.0 * y / self.height - 1.0
        near = self.inverse @ np.array([ndc_x, ndc_y, -1.0, 1.0])
        far = self.inverse @ np.array([ndc_x, ndc_y, 1.0, 1.0])
        near, far = near[:3] / near[3], far[:3] / far[3]
        direction = far - near
        return near, direction / np.linalg.norm(direction)

    def key(self) -> bytes:
        return self.matrix.tobytes() + np.array([self.width, self.height]).tobytes()

    @property
    def world_matrix(self) -> np.ndarray:
        """World -> clip, without the model."""
        return self.projection @ self.view


def drag_plane(view: ViewProjection, point):
    """The plane through ``point`` facing the viewer: (point, unit normal)."""
    return np.asarray(point, dtype=np.float64).copy(), view.forward


def intersect_plane(origin, direction, plane):
    """Where the ray meets the plane, or None when it runs parallel to it or points away."""
    point, normal = plane
    denom = float(np.dot(direction, normal))
    if abs(denom) < 1e-12:
        return None
    t = float(np.dot(point - origin, normal)) / denom
    return None if t < 0.0 else origin + t * np.asarray(direction)


def cursor_on_plane(view: ViewProjection, x, y, plane):
    origin, direction = view.ray(x, y)
    return intersect_plane(origin, direction, plane)


# -- geometry for the ID pass -------------------------------------------------------------------
def segment_quads(positions, parents, radii, view: ViewProjection, min_width_px=4.0):
    """Every branch as a screen-facing quad in normalised device coordinates.

    Returns ``(vertices (6m, 3) float32, node index per vertex (6m,))``; branches with an
    end behind the eye are left out (they cannot be under the cursor anyway, mostly).
    """
    positions = np.asarray(positions, dtype=np.float64)
    parents = np.asarray(parents)
    radii = np.zeros(len(positions)) if radii is None else np.asarray(radii, dtype=np.float64)
    nodes = np.arange(1, len(positions))
    a = view.clip4(positions[parents[1:]])
    b = view.clip4(positions[1:])
    keep = (a[:, 3] > 1e-9) & (b[:, 3] > 1e-9)
    a, b, nodes = a[keep], b[keep], nodes[keep]
    half_px = np.array([0.5 * view.width, 0.5 * view.height])
    na, nb = a[:, :3] / a[:, 3:], b[:, :3] / b[:, 3:]
    screen = (nb[:, :2] - na[:, :2]) * half_px
    length = np.linalg.norm(screen, axis=1, keepdims=True)
    across = np.where(length > 1e-9, np.stack([-screen[:, 1], screen[:, 0]], 1) / np.maximum(length, 1e-9),
                      np.array([1.0, 0.0]))
    scale = view.projection[1, 1] * half_px[1] * view.scale  # object radius -> pixels at w = 1

    def half_width(r, w):
        px = np.maximum(r * scale / w, 0.5 * min_width_px)
        return across * (px[:, None] / half_px)  # back to NDC

    oa = half_width(radii[parents[nodes]], a[:, 3])
    ob = half_width(radii[nodes], b[:, 3])
    corners = np.empty((len(nodes), 4, 3))
    corners[:, 0, :2], corners[:, 1, :2] = na[:, :2] - oa, na[:, :2] + oa
    corners[:, 2, :2], corners[:, 3, :2] = nb[:, :2] + ob, nb[:, :2] - ob
    corners[:, :2, 2], corners[:, 2:, 2] = na[:, 2:3], nb[:, 2:3]
    verts = corners[:, [0, 1, 2, 0, 2, 3]].reshape(-1, 3).astype(np.float32)
    return verts, np.repeat(nodes, 6)


# -- the GPU pass ---------------------------------------------------------------------------
class IdPicker:
    """Draws the ID pass into an offscreen buffer and answers "which branch is at (x, y)".

    The read-back image is kept until the view or the pose changes (``key``), so hovering
    over a still tree costs one array lookup.
    """

    def __init__(self):
        self._offscreen = None
        self._size = None
        self.image = None  # (height, width) int64 node index, -1 for nothing
        self.key = None

    def _target(self, width, height):
        import gpu
        if self._size != (width, height):
            self.free()
            self._offscreen = gpu.types.GPUOffScreen(width, height)
            self._size = (width, height)
        return self._offscreen

    def render(self, width, height, *draws):
        """Clear an offscreen ID target, call each ``draw()`` inside it, read the IDs back."""
        import gpu
        offscreen = self._target(width, height)
        pixels = gpu.types.Buffer("UBYTE", width * height * 4)  # flat: see NOTES.md
        with offscreen.bind():
            framebuffer = gpu.state.active_framebuffer_get()
            framebuffer.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            gpu.state.depth_test_set("LESS_EQUAL")
            gpu.state.depth_mask_set(True)
            gpu.state.blend_set("NONE")
            for draw in draws:
                draw()
            framebuffer.read_color(0, 0, width, height, 4, 0, "UBYTE", data=pixels)
            gpu.state.depth_test_set("NONE")
        image = np.asarray(pixels, dtype=np.uint8).reshape(height, width, 4)
        self.image = decode_codes(image)
        return self.image

    @staticmethod
    def triangles_drawer(vertices, ids, matrix=None):
        """A draw call for ``render``: triangles (3t, 3) in clip space (or through ``matrix``)."""
        import gpu
        from gpu_extras.batch import batch_for_shader
        shader = gpu.shader.from_builtin("FLAT_COLOR")
        batch = batch_for_shader(shader, "TRIS", {"pos": vertices, "color": encode_ids(ids)})

        def draw():
            with gpu.matrix.push_pop(), gpu.matrix.push_pop_projection():
                gpu.matrix.load_identity()
                gpu.matrix.load_projection_matrix(_matrix(np.eye(4) if matrix is None else matrix))
                batch.draw(shader)
        return draw

    def skeleton_drawer(self, positions, parents, radii, view: ViewProjection, min_width_px=4.0):
        """A draw call for ``render``: every branch as a screen-facing quad at least a few pixels wide."""
        vertices, ids = segment_quads(positions, parents, radii, view, min_width_px)
        return self.triangles_drawer(vertices, ids)

    def render_skeleton(self, positions, parents, radii, view: ViewProjection, min_width_px=4.0, key=None):
        """The ID pass from skeleton segments; ``key`` (e.g. the pose version) skips redraws."""
        full_key = (view.key(), key)
        if key is not None and full_key == self.key and self.image is not None:
            return self.image
        draw = self.skeleton_drawer(positions, parents, radii, view, min_width_px)
        self.key = full_key
        return self.render(view.width, view.height, draw)

    def render_mesh(self, vertices, triangles, branch_of_vertex, view: ViewProjection):
        """The ID pass from the tube mesh: triangles (t, 3) of world vertices, each vertex's branch."""
        corners = np.asarray(triangles, dtype=np.int64).reshape(-1)
        verts = np.asarray(vertices, dtype=np.float32)[corners]
        ids = np.asarray(branch_of_vertex)[corners]
        self.key = None
        return self.render(view.width, view.height, self.triangles_drawer(verts, ids, view.matrix))

    def pick(self, x, y, tolerance=0):
        """The node whose branch is at pixel (x, y), the nearest within ``tolerance`` pixels, or None."""
        if self.image is None:
            raise ValueError("render the ID pass before picking")
        h, w = self.image.shape
        x, y = int(round(x)), int(round(y))
        r = int(tolerance)
        y0, y1, x0, x1 = max(y - r, 0), min(y + r + 1, h), max(x - r, 0), min(x + r + 1, w)
        if y0 >= y1 or x0 >= x1:
            return None
        window = self.image[y0:y1, x0:x1]
        hits = np.argwhere(window >= 0)
        if not len(hits):
            return None
        nearest = hits[np.argmin(((hits - [y - y0, x - x0]) ** 2).sum(1))]
        return int(window[nearest[0], nearest[1]])

    def free(self):
        if self._offscreen is not None:
            self._offscreen.free()
        self._offscreen, self._size, self.image, self.key = None, None, None, None


def _matrix(array):
    from mathutils import Matrix
    return Matrix(np.asarray(array, dtype=np.float64).tolist())
