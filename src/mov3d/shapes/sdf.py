"""Signed-distance shape programs.

A shape is a tree of nodes: primitives (box, rounded box, sphere, ellipsoid, cylinder, capsule,
cone frustum, torus, half-space) in their own local frame, rigid transforms with an optional uniform
scale, and the set operations union / intersection / difference, plus :class:`Shell` (hollow with a
wall thickness). Every node maps points to a signed value, negative inside::

    >>> seat = Box((0.2, 0.2, 0.02)).translate((0, 0, 0.45))
    >>> leg = Cylinder(0.02, 0.22).translate((0.17, 0.17, 0.22))
    >>> chair = seat | leg
    >>> chair(np.zeros((1, 3))) > 0
    array([ True])

Values are exact Euclidean distances for primitives (the ellipsoid gives a Lipschitz-1 bound with the
exact zero set) and lower bounds of the distance after set operations: ``|f(p)| <= dist(p, surface)``.
The voxelizer relies on that bound to supersample only near the surface.

Every node also knows its primitive parts (:meth:`SDF.parts`), each with its world transform and its
role in the program (solid material, or a cut/cavity), which later stages use as collision geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mov3d.errors import ParameterError

__all__ = [
    "SDF", "Part", "Box", "RoundedBox", "Sphere", "Ellipsoid", "Cylinder", "Capsule", "Cone", "Torus",
    "HalfSpace", "Transformed", "Union", "Intersection", "Difference", "Shell", "union",
    "rotation_matrix",
]


def _length(v: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("...i,...i->...", v, v))


def rotation_matrix(axis: str | np.ndarray, angle_rad: float) -> np.ndarray:
    """Right-handed rotation by ``angle_rad`` about ``axis`` ('x', 'y', 'z' or a 3-vector).

    Returns a float64 array of shape (3, 3) that maps local coordinates to parent coordinates.
    """
    if isinstance(axis, str):
        axis = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}[axis]
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    x, y, z = a
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    cross = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return c * np.eye(3) + s * cross + (1 - c) * np.outer(a, a)


@dataclass(frozen=True)
class Part:
    """One primitive of a shape program, placed in the shape's frame.

    Attributes:
        primitive: the primitive in its own local frame.
        rotation: (3, 3) local-to-shape rotation.
        translation: (3,) position of the primitive's local origin, in shape units.
        scale: uniform scale from local to shape units.
        role: ``"solid"`` (adds material), ``"cut"`` (removes material: the right side of a
            difference, or the cavity of a shell) or ``"clip"`` (one side of an intersection).
    """

    primitive: SDF
    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    role: str

    def to_dict(self) -> dict:
        return {
            "primitive": self.primitive.describe(),
            "rotation": np.round(self.rotation, 12).tolist(),
            "translation": np.round(self.translation, 12).tolist(),
            "scale": float(self.scale),
            "role": self.role,
        }


class SDF:
    """A node of a signed-distance program. Call it on points of shape (P, 3) to get (P,) values."""

    def __call__(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ParameterError(f"points must have shape (P, 3), got {points.shape}")
        return self.evaluate(points)

    def evaluate(self, points: np.ndarray) -> np.ndarray:  # (P, 3) float64 -> (P,)
        raise NotImplementedError

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """A conservative axis-aligned box ``(lo, hi)``, each of shape (3,), holding the solid."""
        raise NotImplementedError

    def _parts(self, rot: np.ndarray, trans: np.ndarray, scale: float, role: str) -> list[Part]:
        return [Part(self, rot, trans, scale, role)]

    def parts(self) -> list[Part]:
        """The primitive leaves of the program, in program order, with world placement and role."""
        return self._parts(np.eye(3), np.zeros(3), 1.0, "solid")

    def describe(self) -> dict:
        """A JSON-serialisable description of the node (and its children)."""
        raise NotImplementedError

    # -- building -------------------------------------------------------------------------------
    def translate(self, offset) -> Transformed:
        return Transformed(self, translation=offset)

    def rotate(self, axis: str | np.ndarray, angle_rad: float) -> Transformed:
        return Transformed(self, rotation=rotation_matrix(axis, angle_rad))

    def scale(self, factor: float) -> Transformed:
        return Transformed(self, scale=factor)

    def shell(self, thickness: float) -> Shell:
        return Shell(self, thickness)

    def __or__(self, other: SDF) -> Union:
        return Union([self, other])

    def __and__(self, other: SDF) -> Intersection:
        return Intersection(self, other)

    def __sub__(self, other: SDF) -> Difference:
        return Difference(self, other)


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ParameterError(f"{name} must be a positive finite number, got {value!r}")
    return value


def _positive3(name: str, values) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(values, dtype=np.float64), (3,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ParameterError(f"{name} must be three positive finite numbers, got {values!r}")
    return arr


class Box(SDF):
    """Axis-aligned box centred at the origin with half extents ``half_size`` (3,)."""

    def __init__(self, half_size):
        self.half_size = _positive3("Box half_size", half_size)

    def evaluate(self, p):
        q = np.abs(p) - self.half_size
        return _length(np.maximum(q, 0.0)) + np.minimum(q.max(axis=1), 0.0)

    def bounds(self):
        return -self.half_size.copy(), self.half_size.copy()

    def describe(self):
        return {"type": "box", "half_size": self.half_size.tolist()}


class RoundedBox(SDF):
    """Box with half extents ``half_size`` whose edges are rounded with ``radius``."""

    def __init__(self, half_size, radius: float):
        self.half_size = _positive3("RoundedBox half_size", half_size)
        self.radius = _positive("RoundedBox radius", radius)
        if self.radius >= self.half_size.min():
            raise ParameterError("RoundedBox radius must be smaller than the smallest half size")

    def evaluate(self, p):
        q = np.abs(p) - (self.half_size - self.radius)
        return _length(np.maximum(q, 0.0)) + np.minimum(q.max(axis=1), 0.0) - self.radius

    def bounds(self):
        return -self.half_size.copy(), self.half_size.copy()

    def describe(self):
        return {"type": "rounded_box", "half_size": self.half_size.tolist(), "radius": self.radius}


class Sphere(SDF):
    def __init__(self, radius: float):
        self.radius = _positive("Sphere radius", radius)

    def evaluate(self, p):
        return _length(p) - self.radius

    def bounds(self):
        r = np.full(3, self.radius)
        return -r, r

    def describe(self):
        return {"type": "sphere", "radius": self.radius}


class Ellipsoid(SDF):
    """Axis-aligned ellipsoid with semi-axes ``radii`` (3,).

    The value ``(|p / r| - 1) * min(r)`` has the exact zero set and is Lipschitz-1, so it bounds the
    true distance from below (the exact ellipsoid distance has no closed form).
    """

    def __init__(self, radii):
        self.radii = _positive3("Ellipsoid radii", radii)

    def evaluate(self, p):
        return (_length(p / self.radii) - 1.0) * self.radii.min()

    def bounds(self):
        return -self.radii.copy(), self.radii.copy()

    def describe(self):
        return {"type": "ellipsoid", "radii": self.radii.tolist()}


class Cylinder(SDF):
    """Solid cylinder along z, centred at the origin: ``radius``, ``half_height``."""

    def __init__(self, radius: float, half_height: float):
        self.radius = _positive("Cylinder radius", radius)
        self.half_height = _positive("Cylinder half_height", half_height)

    def evaluate(self, p):
        dx = _length(p[:, :2]) - self.radius
        dz = np.abs(p[:, 2]) - self.half_height
        outside = np.sqrt(np.maximum(dx, 0.0) ** 2 + np.maximum(dz, 0.0) ** 2)
        return outside + np.minimum(np.maximum(dx, dz), 0.0)

    def bounds(self):
        h = np.array([self.radius, self.radius, self.half_height])
        return -h, h

    def describe(self):
        return {"type": "cylinder", "radius": self.radius, "half_height": self.half_height}


class Capsule(SDF):
    """Segment from z = -half_height to +half_height, swept by a sphere of ``radius``."""

    def __init__(self, radius: float, half_height: float):
        self.radius = _positive("Capsule radius", radius)
        self.half_height = _positive("Capsule half_height", half_height)

    def evaluate(self, p):
        q = p.copy()
        q[:, 2] -= np.clip(p[:, 2], -self.half_height, self.half_height)
        return _length(q) - self.radius

    def bounds(self):
        h = np.array([self.radius, self.radius, self.half_height + self.radius])
        return -h, h

    def describe(self):
        return {"type": "capsule", "radius": self.radius, "half_height": self.half_height}


class Cone(SDF):
    """Capped cone (frustum) along z: radius ``radius_bottom`` at z = -half_height, ``radius_top`` at
    z = +half_height. A pointed cone has ``radius_top = 0``. Exact distance (I. Quilez's formula)."""

    def __init__(self, radius_bottom: float, radius_top: float, half_height: float):
        self.radius_bottom = float(radius_bottom)
        self.radius_top = float(radius_top)
        self.half_height = _positive("Cone half_height", half_height)
        if min(self.radius_bottom, self.radius_top) < 0 or max(self.radius_bottom, self.radius_top) <= 0:
            raise ParameterError("Cone radii must be >= 0 and not both zero")

    def evaluate(self, p):
        r1, r2, h = self.radius_bottom, self.radius_top, self.half_height
        qx = _length(p[:, :2])
        qy = p[:, 2]
        k1 = np.array([r2, h])
        k2 = np.array([r2 - r1, 2.0 * h])
        ca_x = qx - np.minimum(qx, np.where(qy < 0.0, r1, r2))
        ca_y = np.abs(qy) - h
        t = np.clip(((k1[0] - qx) * k2[0] + (k1[1] - qy) * k2[1]) / (k2 @ k2), 0.0, 1.0)
        cb_x = qx - k1[0] + k2[0] * t
        cb_y = qy - k1[1] + k2[1] * t
        sign = np.where((cb_x < 0.0) & (ca_y < 0.0), -1.0, 1.0)
        return sign * np.sqrt(np.minimum(ca_x**2 + ca_y**2, cb_x**2 + cb_y**2))

    def bounds(self):
        r = max(self.radius_bottom, self.radius_top)
        h = np.array([r, r, self.half_height])
        return -h, h

    def describe(self):
        return {"type": "cone", "radius_bottom": self.radius_bottom, "radius_top": self.radius_top,
                "half_height": self.half_height}


class Torus(SDF):
    """Torus in the xy plane: ``major_radius`` to the tube's centre line, tube ``minor_radius``."""

    def __init__(self, major_radius: float, minor_radius: float):
        self.major_radius = _positive("Torus major_radius", major_radius)
        self.minor_radius = _positive("Torus minor_radius", minor_radius)

    def evaluate(self, p):
        qx = _length(p[:, :2]) - self.major_radius
        return np.sqrt(qx**2 + p[:, 2] ** 2) - self.minor_radius

    def bounds(self):
        r = self.major_radius + self.minor_radius
        h = np.array([r, r, self.minor_radius])
        return -h, h

    def describe(self):
        return {"type": "torus", "major_radius": self.major_radius, "minor_radius": self.minor_radius}


class HalfSpace(SDF):
    """The half-space ``dot(n, p) <= offset`` (``normal`` is normalised). Unbounded: use it to clip."""

    def __init__(self, normal, offset: float):
        n = np.asarray(normal, dtype=np.float64)
        norm = np.linalg.norm(n)
        if n.shape != (3,) or not np.isfinite(norm) or norm == 0:
            raise ParameterError(f"HalfSpace normal must be a non-zero 3-vector, got {normal!r}")
        self.normal = n / norm
        self.offset = float(offset)

    def evaluate(self, p):
        return p @ self.normal - self.offset

    def bounds(self):
        lo = np.full(3, -np.inf)
        hi = np.full(3, np.inf)
        for axis in range(3):  # an axis-aligned half-space bounds one side
            if np.isclose(abs(self.normal[axis]), 1.0):
                if self.normal[axis] > 0:
                    hi[axis] = self.offset
                else:
                    lo[axis] = -self.offset
        return lo, hi

    def describe(self):
        return {"type": "half_space", "normal": self.normal.tolist(), "offset": self.offset}


class Transformed(SDF):
    """``child`` placed by a rotation (3, 3), a translation (3,) and a uniform scale."""

    def __init__(self, child: SDF, rotation=None, translation=None, scale: float = 1.0):
        self.child = child
        self.rotation = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
        t = np.zeros(3) if translation is None else np.asarray(translation, dtype=np.float64)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ParameterError(f"translation must be a finite 3-vector, got {translation!r}")
        self.translation = t
        self.scale_factor = _positive("scale", scale)
        if self.rotation.shape != (3, 3) or not np.allclose(self.rotation @ self.rotation.T, np.eye(3)):
            raise ParameterError("rotation must be an orthonormal (3, 3) matrix")

    def translate(self, offset) -> Transformed:  # fold chains of transforms into one node
        return Transformed(self.child, self.rotation, self.translation + np.asarray(offset, float),
                           self.scale_factor)

    def rotate(self, axis, angle_rad) -> Transformed:
        r = rotation_matrix(axis, angle_rad)
        return Transformed(self.child, r @ self.rotation, r @ self.translation, self.scale_factor)

    def scale(self, factor) -> Transformed:
        return Transformed(self.child, self.rotation, self.translation * factor, self.scale_factor * factor)

    def evaluate(self, p):
        local = (p - self.translation) @ self.rotation / self.scale_factor  # R^T (p - t) / s
        return self.child.evaluate(local) * self.scale_factor

    def bounds(self):
        lo, hi = self.child.bounds()
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            if np.allclose(self.rotation, np.eye(3)):
                return lo * self.scale_factor + self.translation, hi * self.scale_factor + self.translation
            return np.full(3, -np.inf), np.full(3, np.inf)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        world = corners * self.scale_factor @ self.rotation.T + self.translation
        return world.min(axis=0), world.max(axis=0)

    def _parts(self, rot, trans, scale, role):
        return self.child._parts(rot @ self.rotation, rot @ self.translation * scale + trans,
                                 scale * self.scale_factor, role)

    def describe(self):
        return {"type": "transform", "rotation": np.round(self.rotation, 12).tolist(),
                "translation": self.translation.tolist(), "scale": self.scale_factor,
                "child": self.child.describe()}


class Union(SDF):
    def __init__(self, children: list[SDF]):
        if not children:
            raise ParameterError("a union needs at least one shape")
        flat: list[SDF] = []
        for c in children:  # (a | b) | c is one n-ary node
            flat.extend(c.children if isinstance(c, Union) else [c])
        self.children = flat

    def evaluate(self, p):
        # A child is evaluated only where its bounding box is nearer than the best value so far:
        # elsewhere it cannot lower the minimum (a child's distance is at least its box's), so the
        # result equals the plain minimum whenever the children are exact distances.
        out = np.full(len(p), np.inf)
        for c, (lo, hi) in zip(self.children, self._child_bounds(), strict=True):
            if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
                np.minimum(out, c.evaluate(p), out=out)
                continue
            box_dist = _length(p - np.clip(p, lo, hi))
            near = np.flatnonzero(box_dist < out)
            if len(near) == len(p):
                np.minimum(out, c.evaluate(p), out=out)
            elif len(near):
                out[near] = np.minimum(out[near], c.evaluate(p[near]))
        return out

    def _child_bounds(self):
        if getattr(self, "_bounds_cache", None) is None:
            self._bounds_cache = [c.bounds() for c in self.children]
        return self._bounds_cache

    def bounds(self):
        los, his = zip(*(c.bounds() for c in self.children), strict=True)
        return np.min(los, axis=0), np.max(his, axis=0)

    def _parts(self, rot, trans, scale, role):
        return [part for c in self.children for part in c._parts(rot, trans, scale, role)]

    def describe(self):
        return {"type": "union", "children": [c.describe() for c in self.children]}


def union(*shapes: SDF) -> Union:
    """Union of any number of shapes."""
    return Union(list(shapes))


class Intersection(SDF):
    def __init__(self, a: SDF, b: SDF):
        self.a, self.b = a, b

    def evaluate(self, p):
        return np.maximum(self.a.evaluate(p), self.b.evaluate(p))

    def bounds(self):
        (alo, ahi), (blo, bhi) = self.a.bounds(), self.b.bounds()
        return np.maximum(alo, blo), np.minimum(ahi, bhi)

    def _parts(self, rot, trans, scale, role):
        return self.a._parts(rot, trans, scale, role) + self.b._parts(rot, trans, scale, "clip")

    def describe(self):
        return {"type": "intersection", "a": self.a.describe(), "b": self.b.describe()}


class Difference(SDF):
    """``a`` with ``b`` removed."""

    def __init__(self, a: SDF, b: SDF):
        self.a, self.b = a, b

    def evaluate(self, p):
        out = self.a.evaluate(p)
        lo, hi = self.b.bounds()
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            return np.maximum(out, -self.b.evaluate(p))
        # b >= (distance to b's box), so -b cannot exceed a where that distance is >= -a: only points
        # deeper inside a than they are far from b's box need b. Same result as the plain maximum.
        box_dist = _length(p - np.clip(p, lo, hi))
        need = np.flatnonzero(box_dist < -out)
        if len(need):
            out[need] = np.maximum(out[need], -self.b.evaluate(p[need]))
        return out

    def bounds(self):
        return self.a.bounds()

    def _parts(self, rot, trans, scale, role):
        return self.a._parts(rot, trans, scale, role) + self.b._parts(rot, trans, scale, "cut")

    def describe(self):
        return {"type": "difference", "a": self.a.describe(), "b": self.b.describe()}


class Shell(SDF):
    """The wall of ``child``: material within ``thickness`` inside its surface (hollow, closed)."""

    def __init__(self, child: SDF, thickness: float):
        self.child = child
        self.thickness = _positive("Shell thickness", thickness)

    def evaluate(self, p):
        d = self.child.evaluate(p)
        return np.maximum(d, -(d + self.thickness))

    def bounds(self):
        return self.child.bounds()

    def _parts(self, rot, trans, scale, role):
        outer = self.child._parts(rot, trans, scale, role)
        # The cavity is the same primitives shrunk by the wall; record them as cuts of the shell.
        return outer + [Part(p.primitive, p.rotation, p.translation, p.scale, "cut")
                        for p in outer if p.role == role]

    def describe(self):
        return {"type": "shell", "thickness": self.thickness, "child": self.child.describe()}

