"""Procedural shape categories: the ten ModelNet10 classes, hollow and concave objects, and generic
objects (balls, blobs, rods, rings, blocks, compounds of primitives).

Each generator draws its parameters from a ``numpy.random.Generator`` and builds a signed-distance
program in metres, z up, standing on z = 0. :func:`make_shape` then puts it in the canonical pose:
centred in the grid cube with its longest side spanning the grid (ShapeNetVox32's normalisation).
Every drawn parameter is kept in :attr:`Shape.params`, so a shape is reproducible from
``(category, seed)`` and inspectable without re-running the generator.

Wall and leg thicknesses are drawn as fractions of the object's longest side of at least 0.04,
so that they survive voxelization at 32³ (one voxel is 1/32 = 0.031 of the longest side).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mov3d.errors import UnknownNameError
from mov3d.shapes.sdf import (
    SDF,
    Box,
    Capsule,
    Cone,
    Cylinder,
    Ellipsoid,
    HalfSpace,
    Part,
    RoundedBox,
    Sphere,
    Torus,
    Transformed,
    rotation_matrix,
    union,
)

__all__ = ["Category", "Shape", "CATEGORIES", "category_names", "make_shape"]


class _Params(dict):
    """Records every parameter a generator draws (so the sample's meta can list them)."""

    def __init__(self, rng: np.random.Generator):
        super().__init__()
        self.rng = rng

    def uniform(self, name: str, lo: float, hi: float) -> float:
        value = float(self.rng.uniform(lo, hi))
        self[name] = round(value, 6)
        return self[name]

    def integer(self, name: str, lo: int, hi: int) -> int:
        """An integer in [lo, hi], both included."""
        value = int(self.rng.integers(lo, hi + 1))
        self[name] = value
        return value

    def choice(self, name: str, options: list[str], p: list[float] | None = None) -> str:
        value = str(options[int(self.rng.choice(len(options), p=p))])
        self[name] = value
        return value

    def flag(self, name: str, p: float = 0.5) -> bool:
        value = bool(self.rng.random() < p)
        self[name] = value
        return value


# -- small builders (all in metres, z up) -----------------------------------------------------------

def _box(center, half) -> SDF:
    return Box(half).translate(center)


def _rbox(center, half, radius) -> SDF:
    half = np.asarray(half, float)
    return RoundedBox(half, min(radius, 0.9 * half.min())).translate(center)


def _cyl(center, radius, half_height, axis: str = "z") -> SDF:
    c = Cylinder(radius, half_height)
    if axis == "x":
        c = c.rotate("y", math.pi / 2)
    elif axis == "y":
        c = c.rotate("x", math.pi / 2)
    return c.translate(center)


def _legs(p: _Params, x_half: float, y_half: float, height: float, thickness: float, z0: float = 0.0) -> SDF:
    """Four legs at the corners of a rectangle, from z0 up to z0 + height."""
    style = p.choice("leg_style", ["square", "round", "tapered"])
    inset = thickness
    legs = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            c = (sx * (x_half - inset), sy * (y_half - inset), z0 + height / 2)
            if style == "square":
                legs.append(_box(c, (thickness / 2, thickness / 2, height / 2)))
            elif style == "round":
                legs.append(_cyl(c, thickness / 2, height / 2))
            else:
                legs.append(Cone(thickness * 0.4, thickness * 0.6, height / 2).translate(c))
    return union(*legs)


def _drawer_fronts(p: _Params, x_half: float, front_y: float, z_lo: float, z_hi: float, rows: int,
                   cols: int, gap: float) -> tuple[list[SDF], list[SDF]]:
    """Grooves (to subtract) between drawers on the face at y = front_y, and their handles."""
    grooves: list[SDF] = []
    handles: list[SDF] = []
    height = (z_hi - z_lo) / rows
    width = 2 * x_half / cols
    handle = p.choice("handle", ["knob", "bar"])
    for r in range(rows):
        zc = z_lo + (r + 0.5) * height
        if r:
            grooves.append(_box((0, front_y, z_lo + r * height), (x_half * 0.96, gap, gap / 2)))
        for c in range(cols):
            xc = -x_half + (c + 0.5) * width
            if c:
                grooves.append(_box((-x_half + c * width, front_y, zc), (gap / 2, gap, height / 2 * 0.96)))
            if handle == "knob":
                handles.append(Sphere(gap * 1.6).translate((xc, front_y - gap, zc)))
            else:
                handles.append(_box((xc, front_y - gap, zc), (width * 0.18, gap, gap * 0.9)))
    return grooves, handles


# -- ModelNet10 ------------------------------------------------------------------------------------

def _bathtub(p: _Params) -> SDF:
    length = p.uniform("length", 1.4, 1.9)
    width = p.uniform("width", 0.6, 0.9)
    height = p.uniform("height", 0.42, 0.62)
    wall = p.uniform("wall", 0.045, 0.08) * length
    corner = p.uniform("corner_radius", 0.05, 0.25) * width
    feet = p.flag("claw_feet", 0.35)
    lift = p.uniform("feet_height", 0.08, 0.16) if feet else 0.0
    outer = _rbox((0, 0, lift + height / 2), (length / 2, width / 2, height / 2), corner)
    cavity = _rbox((0, 0, lift + wall + height / 2 + wall),
                   (length / 2 - wall, width / 2 - wall, height / 2 + wall), max(corner - wall, 0.01))
    tub = outer - cavity
    if p.flag("rim", 0.5):
        rim_t = wall * 0.8
        rim = _rbox((0, 0, lift + height - rim_t / 2), (length / 2 + wall * 0.6, width / 2 + wall * 0.6, rim_t / 2),
                    corner)
        tub = union(tub, rim) - cavity
    if feet:
        foot_r = p.uniform("foot_radius", 0.035, 0.06)
        tub = union(tub, *[Sphere(foot_r).translate((sx * (length / 2 - 2 * foot_r), sy * (width / 2 - 2 * foot_r),
                                                      foot_r)) for sx in (-1, 1) for sy in (-1, 1)],
                    *[_cyl((sx * (length / 2 - 2 * foot_r), sy * (width / 2 - 2 * foot_r), (foot_r + lift) / 2 + 0.01),
                           foot_r * 0.6, (lift - foot_r) / 2 + 0.02) for sx in (-1, 1) for sy in (-1, 1)])
    return tub


def _bed(p: _Params) -> SDF:
    length = p.uniform("length", 1.9, 2.2)
    width = p.uniform("width", 0.9, 1.8)
    leg_h = p.uniform("leg_height", 0.08, 0.3)
    frame_h = p.uniform("frame_height", 0.12, 0.3)
    mattress_h = p.uniform("mattress_height", 0.15, 0.3)
    board_t = p.uniform("board_thickness", 0.05, 0.1)
    head_h = p.uniform("headboard_height", 0.5, 1.0)
    frame = _box((0, 0, leg_h + frame_h / 2), (length / 2, width / 2, frame_h / 2))
    mattress = _rbox((board_t / 2, 0, leg_h + frame_h + mattress_h / 2),
                     (length / 2 - board_t * 1.2, width / 2 * 0.97, mattress_h / 2), 0.05)
    headboard = _box((-length / 2 + board_t / 2, 0, (leg_h + frame_h + head_h) / 2),
                     (board_t / 2, width / 2, (leg_h + frame_h + head_h) / 2))
    parts = [frame, mattress, headboard]
    if p.flag("footboard", 0.5):
        foot_h = p.uniform("footboard_height", 0.1, 0.45)
        parts.append(_box((length / 2 - board_t / 2, 0, (leg_h + frame_h + foot_h) / 2),
                          (board_t / 2, width / 2, (leg_h + frame_h + foot_h) / 2)))
    if p.flag("platform", 0.3):
        parts.append(_box((0, 0, leg_h / 2), (length / 2 * 0.95, width / 2 * 0.95, leg_h / 2 + 0.01)))
    else:
        parts.append(_legs(p, length / 2, width / 2, leg_h + 0.01, 0.07))
    for i in range(p.integer("pillows", 0, 2)):
        yc = 0.0 if width < 1.2 else (-0.25 + 0.5 * i) * width
        parts.append(Ellipsoid((0.15, min(0.3, width / 4), 0.07)).translate(
            (-length / 2 + board_t + 0.2, yc, leg_h + frame_h + mattress_h + 0.04)))
    return union(*parts)


def _chair(p: _Params) -> SDF:
    width = p.uniform("seat_width", 0.4, 0.55)
    depth = p.uniform("seat_depth", 0.38, 0.55)
    seat_h = p.uniform("seat_height", 0.4, 0.5)
    seat_t = p.uniform("seat_thickness", 0.04, 0.08)
    back_h = p.uniform("back_height", 0.3, 0.55)
    leg_t = p.uniform("leg_thickness", 0.04, 0.055)
    tilt = p.uniform("back_tilt_deg", 0.0, 15.0)
    seat = _box((0, 0, seat_h - seat_t / 2), (depth / 2, width / 2, seat_t / 2))
    parts = [seat]
    base = p.choice("base", ["four_legs", "pedestal", "sled"], p=[0.6, 0.25, 0.15])
    if base == "four_legs":
        parts.append(_legs(p, depth / 2, width / 2, seat_h - seat_t + 0.01, leg_t))
    elif base == "pedestal":
        parts.append(_cyl((0, 0, seat_h / 2), leg_t * 0.7, seat_h / 2 - seat_t / 2))
        arm = max(width, depth) * 0.45
        for i in range(5):
            spoke = _box((arm / 2, 0, leg_t / 2), (arm / 2, leg_t / 2, leg_t / 2))
            parts.append(spoke.rotate("z", 2 * math.pi * i / 5))
    else:  # two sled runners joined by uprights
        for sy in (-1, 1):
            parts.append(_box((0, sy * (width / 2 - leg_t / 2), leg_t / 2), (depth / 2, leg_t / 2, leg_t / 2)))
            for sx in (-1, 1):
                parts.append(_box((sx * (depth / 2 - leg_t), sy * (width / 2 - leg_t / 2), seat_h / 2),
                                  (leg_t / 2, leg_t / 2, seat_h / 2 - seat_t / 2)))
    back_t = p.uniform("back_thickness", 0.035, 0.06)
    back_style = p.choice("back_style", ["panel", "slats", "frame"])
    pivot = np.array([-depth / 2 + back_t / 2, 0.0, seat_h])
    if back_style == "panel":
        back = _box((0, 0, back_h / 2), (back_t / 2, width / 2, back_h / 2))
    else:
        posts = [_box((0, sy * (width / 2 - back_t / 2), back_h / 2), (back_t / 2, back_t / 2, back_h / 2))
                 for sy in (-1, 1)]
        rail = _box((0, 0, back_h - back_t), (back_t / 2, width / 2, back_t))
        pieces = [*posts, rail]
        if back_style == "slats":
            n = p.integer("slats", 2, 5)
            for i in range(n):
                y = -width / 2 + (i + 1) * width / (n + 1)
                pieces.append(_box((0, y, back_h / 2), (back_t / 2 * 0.8, back_t * 0.6, back_h / 2)))
        else:
            pieces.append(_box((0, 0, back_h * 0.45), (back_t / 2 * 0.8, width / 2, back_t * 0.8)))
        back = union(*pieces)
    parts.append(Transformed(back, rotation_matrix("y", -math.radians(tilt)), pivot))
    if p.flag("arms", 0.35):
        arm_h = p.uniform("arm_height", 0.18, 0.28)
        for sy in (-1, 1):
            y = sy * (width / 2 + leg_t / 2)
            parts.append(_box((0, y, seat_h + arm_h), (depth / 2, leg_t / 2 * 1.2, leg_t / 2)))
            parts.append(_box((depth / 2 - leg_t, y, seat_h + arm_h / 2), (leg_t / 2, leg_t / 2, arm_h / 2)))
    return union(*parts)


def _desk(p: _Params) -> SDF:
    width = p.uniform("width", 1.0, 1.6)
    depth = p.uniform("depth", 0.5, 0.8)
    height = p.uniform("height", 0.71, 0.78)
    top_t = p.uniform("top_thickness", 0.03, 0.06)
    top = _box((0, 0, height - top_t / 2), (width / 2, depth / 2, top_t / 2))
    parts = [top]
    support = p.choice("support", ["legs", "panels"])
    panel_t = p.uniform("panel_thickness", 0.06, 0.08)
    if support == "legs":
        parts.append(_legs(p, width / 2, depth / 2, height - top_t + 0.01, panel_t))
    else:
        for sx in (-1, 1):
            parts.append(_box((sx * (width / 2 - panel_t / 2), 0, (height - top_t) / 2),
                              (panel_t / 2, depth / 2 * 0.95, (height - top_t) / 2 + 0.01)))
    grooves: list[SDF] = []
    handles: list[SDF] = []
    if p.flag("drawer_pedestal", 0.6):
        ped_w = p.uniform("pedestal_width", 0.3, 0.45)
        rows = p.integer("drawers", 1, 4)
        side = p.choice("pedestal_side", ["left", "right"])
        sx = -1 if side == "left" else 1
        xc = sx * (width / 2 - ped_w / 2)
        ped_h = height - top_t
        parts.append(_box((xc, 0, ped_h / 2), (ped_w / 2, depth / 2 * 0.95, ped_h / 2 + 0.01)))
        g, h = _drawer_fronts(p, ped_w / 2 * 0.9, depth / 2 * 0.95, 0.02, ped_h - 0.02, rows, 1, 0.012)
        grooves += [s.translate((xc, 0, 0)) for s in g]
        handles += [s.translate((xc, 0, 0)) for s in h]
    if p.flag("modesty_panel", 0.5):
        parts.append(_box((0, -depth / 2 + 0.04, height - top_t - 0.2), (width / 2 * 0.9, 0.015, 0.2)))
    body = union(*parts)
    if grooves:
        body = body - union(*grooves)
    return union(body, *handles) if handles else body


def _dresser(p: _Params) -> SDF:
    width = p.uniform("width", 0.8, 1.6)
    depth = p.uniform("depth", 0.4, 0.55)
    height = p.uniform("height", 0.7, 1.3)
    base_h = p.uniform("base_height", 0.04, 0.15)
    rows = p.integer("drawer_rows", 3, 6)
    cols = p.integer("drawer_columns", 1, 2 if width > 1.1 else 1)
    body = _box((0, 0, base_h + (height - base_h) / 2), (width / 2, depth / 2, (height - base_h) / 2))
    grooves, handles = _drawer_fronts(p, width / 2, depth / 2, base_h, height - 0.03, rows, cols, 0.012)
    body = body - union(*grooves) if grooves else body
    top = _box((0, 0, height + 0.015), (width / 2 + 0.02, depth / 2 + 0.02, 0.015))
    if p.choice("base", ["plinth", "legs"]) == "plinth":
        base = _box((0, 0, base_h / 2), (width / 2 * 0.97, depth / 2 * 0.95, base_h / 2 + 0.005))
    else:
        base = _legs(p, width / 2, depth / 2, base_h + 0.01, 0.06)
    return union(body, top, base, *handles)


def _monitor(p: _Params) -> SDF:
    width = p.uniform("screen_width", 0.45, 0.75)
    aspect = p.uniform("aspect", 0.5, 0.75)
    height = width * aspect
    thick = p.uniform("screen_thickness", 0.03, 0.06)
    neck_h = p.uniform("neck_height", 0.08, 0.2)
    tilt = p.uniform("tilt_deg", -5.0, 12.0)
    screen = _box((0, 0, height / 2), (thick / 2, width / 2, height / 2))
    if p.flag("back_housing", 0.5):
        screen = union(screen, _rbox((-thick, 0, height / 2), (thick, width / 3, height / 3), 0.02))
    if p.flag("bezel", 0.6):
        screen = screen - _box((thick / 2, 0, height / 2), (0.01, width / 2 * 0.92, height / 2 * 0.88))
    z_screen = neck_h + 0.02
    head = Transformed(screen, rotation_matrix("y", -math.radians(tilt)), (0, 0, z_screen))
    neck = _box((-thick * 0.8, 0, (z_screen + height * 0.4) / 2), (0.02, 0.04, (z_screen + height * 0.4) / 2))
    if p.choice("stand", ["disc", "plate"]) == "disc":
        stand = _cyl((-thick * 0.8, 0, 0.01), p.uniform("stand_radius", 0.1, 0.16), 0.01)
    else:
        stand = _box((-thick * 0.8, 0, 0.01), (0.12, p.uniform("stand_half_width", 0.1, 0.2), 0.01))
    return union(head, neck, stand)


def _night_stand(p: _Params) -> SDF:
    width = p.uniform("width", 0.4, 0.6)
    depth = p.uniform("depth", 0.35, 0.5)
    height = p.uniform("height", 0.45, 0.7)
    leg_h = p.uniform("leg_height", 0.03, 0.15)
    body = _box((0, 0, leg_h + (height - leg_h) / 2), (width / 2, depth / 2, (height - leg_h) / 2))
    drawers = p.integer("drawers", 1, 3)
    shelf = p.flag("open_shelf", 0.5)
    z_lo = leg_h + 0.03
    if shelf:  # an open compartment under the drawers, cut into the front
        wall = 0.03
        shelf_h = (height - leg_h) * 0.45
        body = body - _box((0, depth * 0.1, z_lo + shelf_h / 2), (width / 2 - wall, depth / 2, shelf_h / 2))
        z_lo += shelf_h + 0.02
    grooves, handles = _drawer_fronts(p, width / 2, depth / 2, z_lo, height - 0.02, drawers, 1, 0.01)
    if grooves:
        body = body - union(*grooves)
    legs = _legs(p, width / 2, depth / 2, leg_h + 0.01, 0.045)
    return union(body, legs, *handles)


def _sofa(p: _Params) -> SDF:
    seats = p.integer("seats", 1, 3)
    seat_w = p.uniform("seat_width", 0.55, 0.7)
    depth = p.uniform("depth", 0.8, 1.0)
    leg_h = p.uniform("leg_height", 0.04, 0.14)
    base_h = p.uniform("base_height", 0.18, 0.28)
    cushion_h = p.uniform("cushion_height", 0.1, 0.18)
    back_h = p.uniform("back_height", 0.35, 0.55)
    back_t = p.uniform("back_thickness", 0.15, 0.25)
    arm_w = p.uniform("arm_width", 0.1, 0.25)
    arm_h = p.uniform("arm_height", 0.15, 0.3)
    inner_w = seats * seat_w
    total_w = inner_w + 2 * arm_w
    base = _rbox((0, 0, leg_h + base_h / 2), (depth / 2, total_w / 2, base_h / 2), 0.04)
    parts = [base]
    z_seat = leg_h + base_h
    for i in range(seats):
        yc = -inner_w / 2 + (i + 0.5) * seat_w
        parts.append(_rbox((back_t / 2, yc, z_seat + cushion_h / 2),
                           ((depth - back_t) / 2 * 0.98, seat_w / 2 * 0.97, cushion_h / 2), 0.04))
    parts.append(_rbox((-depth / 2 + back_t / 2, 0, z_seat + back_h / 2),
                       (back_t / 2, total_w / 2, back_h / 2 + 0.02), 0.05))
    if p.flag("arms", 0.85):
        for sy in (-1, 1):
            parts.append(_rbox((0, sy * (total_w / 2 - arm_w / 2), z_seat + arm_h / 2),
                               (depth / 2, arm_w / 2, arm_h / 2 + 0.02), 0.04))
    parts.append(_legs(p, depth / 2, total_w / 2, leg_h + 0.01, 0.05))
    return union(*parts)


def _table(p: _Params) -> SDF:
    height = p.uniform("height", 0.4, 0.78)
    top_t = p.uniform("top_thickness", 0.03, 0.06)
    top_shape = p.choice("top_shape", ["rectangle", "round", "rounded"])
    if top_shape == "round":
        radius = p.uniform("radius", 0.35, 0.6)
        half_x = half_y = radius
        top = _cyl((0, 0, height - top_t / 2), radius, top_t / 2)
    else:
        half_x = p.uniform("length", 0.7, 1.8) / 2
        half_y = p.uniform("width", 0.5, 1.0) / 2
        top = _rbox((0, 0, height - top_t / 2), (half_x, half_y, top_t / 2), 0.9 * top_t / 2)
        if top_shape == "rounded":
            top = top & _cyl((0, 0, height - top_t / 2), math.hypot(half_x, half_y) * 0.93, top_t)
    parts = [top]
    leg_t = p.uniform("leg_thickness", 0.045, 0.07)
    base = p.choice("base", ["four_legs", "pedestal"], p=[0.7, 0.3])
    if base == "four_legs":
        hx, hy = (half_x * 0.72, half_y * 0.72) if top_shape == "round" else (half_x, half_y)
        parts.append(_legs(p, hx, hy, height - top_t + 0.01, leg_t))
        if p.flag("apron", 0.5):
            parts.append(_box((0, 0, height - top_t - 0.04), (hx - leg_t, hy - leg_t, 0.04)) -
                         _box((0, 0, height - top_t - 0.04), (hx - 2 * leg_t, hy - 2 * leg_t, 0.06)))
        if p.flag("lower_shelf", 0.3):
            parts.append(_box((0, 0, height * 0.25), (hx - leg_t / 2, hy - leg_t / 2, top_t / 2)))
    else:
        parts.append(_cyl((0, 0, height / 2), leg_t * 1.3, height / 2))
        parts.append(Cone(min(half_x, half_y) * 0.6, leg_t * 1.3, 0.04).translate((0, 0, 0.04)))
    return union(*parts)


def _toilet(p: _Params) -> SDF:
    bowl_rx = p.uniform("bowl_length", 0.5, 0.7) / 2
    bowl_ry = p.uniform("bowl_width", 0.34, 0.42) / 2
    bowl_rz = p.uniform("bowl_depth", 0.18, 0.25)
    seat_h = p.uniform("seat_height", 0.38, 0.45)
    wall = p.uniform("wall", 0.04, 0.06) * 0.8
    centre = (bowl_rx * 0.2, 0, seat_h)
    outer = Ellipsoid((bowl_rx, bowl_ry, bowl_rz)).translate(centre)
    inner = Ellipsoid((bowl_rx - wall, bowl_ry - wall, bowl_rz - wall)).translate(centre)
    bowl = (outer - inner) & HalfSpace((0, 0, 1), seat_h)
    pedestal = Cone(bowl_ry * 0.9, bowl_ry * 0.6, seat_h / 2).translate((bowl_rx * 0.1, 0, seat_h / 2))
    body = union(bowl, pedestal) - inner
    parts = [body]
    if p.flag("seat_ring", 0.7):
        ring = Torus(bowl_ry * 0.8, wall * 0.6).translate((bowl_rx * 0.2, 0, seat_h + wall * 0.5))
        parts.append(ring)
    tank = p.choice("tank", ["tank", "low_tank", "none"], p=[0.6, 0.25, 0.15])
    if tank != "none":
        tank_h = p.uniform("tank_height", 0.3, 0.45) if tank == "tank" else p.uniform("tank_height", 0.15, 0.25)
        tank_d = p.uniform("tank_depth", 0.15, 0.22)
        tank_w = p.uniform("tank_width", 0.38, 0.5)
        x = -bowl_rx * 0.8 - tank_d / 2 + 0.05
        parts.append(_rbox((x, 0, seat_h + tank_h / 2 - 0.05), (tank_d / 2, tank_w / 2, tank_h / 2), 0.02))
        parts.append(_box((x + 0.05, 0, seat_h / 2), (tank_d / 2, bowl_ry * 0.6, seat_h / 2)))
    return union(*parts)


# -- hollow and concave objects --------------------------------------------------------------------

def _bowl(p: _Params) -> SDF:
    radius = p.uniform("radius", 0.06, 0.15)
    flatten = p.uniform("height_ratio", 0.55, 1.0)
    wall = p.uniform("wall", 0.045, 0.07) * 2 * radius
    cut = p.uniform("rim_height", 0.0, 0.35) * radius * flatten
    solid = Ellipsoid((radius, radius, radius * flatten))
    bowl = solid.shell(wall) & HalfSpace((0, 0, 1), cut)
    if p.flag("foot_ring", 0.6):
        bottom = -radius * flatten
        foot_h = 0.1 * radius
        ring = _cyl((0, 0, bottom), radius * 0.45, foot_h) - _cyl((0, 0, bottom), radius * 0.32, 2 * foot_h)
        # The ring's upper half overlaps the bowl; cut the cavity again so it stays empty.
        bowl = union(bowl, ring) - Ellipsoid((radius - wall, radius - wall, radius * flatten - wall))
    return bowl


def _mug(p: _Params) -> SDF:
    radius = p.uniform("radius", 0.035, 0.055)
    height = p.uniform("height", 0.08, 0.13)
    wall = p.uniform("wall", 0.045, 0.06) * max(height, 2 * radius)
    bottom = p.uniform("bottom_thickness", 1.0, 1.8) * wall
    outer = _cyl((0, 0, height / 2), radius, height / 2)
    cavity = _cyl((0, 0, bottom + height / 2), radius - wall, height / 2)
    handle_r = p.uniform("handle_radius", 0.3, 0.45) * height
    handle_t = p.uniform("handle_thickness", 0.5, 0.8) * wall * 1.3
    handle = Torus(handle_r, max(handle_t, 0.4 * wall)).rotate("x", math.pi / 2).translate((radius, 0, height / 2))
    if p.flag("taper", 0.4):
        outer = Cone(radius * 0.85, radius, height / 2).translate((0, 0, height / 2))
        cavity = Cone(radius * 0.85 - wall, radius - wall, height / 2).translate((0, 0, bottom + height / 2))
    return union(outer, handle) - cavity


def _bottle(p: _Params) -> SDF:
    # Proportions are those of jars, flasks and milk bottles: a wine bottle's 3.7 cm radius on a
    # 30 cm height would leave a neck one voxel wide at 32³, too narrow to stay open.
    total_h = p.uniform("height", 0.16, 0.34)
    radius = p.uniform("radius_ratio", 0.2, 0.35) * total_h
    body_h = p.uniform("body_fraction", 0.55, 0.7) * total_h
    shoulder_h = p.uniform("shoulder_fraction", 0.1, 0.2) * total_h
    neck_h = total_h - body_h - shoulder_h
    wall = p.uniform("wall", 0.04, 0.05) * total_h
    # the opening's radius stays at least 0.07 of the height (over two voxels at 32³)
    neck_r = max(p.uniform("neck_ratio", 0.45, 0.7) * radius, wall + 0.07 * total_h)
    body = _cyl((0, 0, body_h / 2), radius, body_h / 2)
    cav_body = _cyl((0, 0, (wall + body_h) / 2 + 0.001), radius - wall, (body_h - wall) / 2 + 0.001)
    if p.flag("rounded_bottom", 0.5):  # a capsule's lower half under the upper half of the cylinder
        cap_h = max(body_h / 2 - radius, 0.005)
        lower = _box((0, 0, body_h / 4), (radius, radius, body_h / 4))
        body = union(Capsule(radius, cap_h).translate((0, 0, body_h / 2)) & lower,
                     _cyl((0, 0, body_h * 0.75), radius, body_h / 4 + 0.001))
        cav_body = union(Capsule(radius - wall, cap_h).translate((0, 0, body_h / 2)) & cav_body,
                         _cyl((0, 0, body_h * 0.75 + 0.001), radius - wall, body_h / 4 + 0.001))
    shoulder = Cone(radius, neck_r, shoulder_h / 2).translate((0, 0, body_h + shoulder_h / 2))
    neck = _cyl((0, 0, body_h + shoulder_h + neck_h / 2), neck_r, neck_h / 2 + 0.002)
    # The cavity is built from its own parts: the shell of a union would leave walls where the parts
    # meet inside (the union's inner distance is only a bound there). The slanted wall of the
    # shoulder keeps its thickness by offsetting the inner cone by wall / cos(slant).
    offset = wall * math.hypot(radius - neck_r, shoulder_h) / shoulder_h
    cav_shoulder = Cone(max(radius - offset, 0.3 * radius), max(neck_r - offset, 0.5 * (neck_r - wall)),
                        shoulder_h / 2 + 0.001).translate((0, 0, body_h + shoulder_h / 2))
    neck_base = body_h + shoulder_h
    opening = _cyl((0, 0, (neck_base + total_h) / 2 + wall), neck_r - wall, (total_h - neck_base) / 2 + 2 * wall)
    cavity = union(cav_body, cav_shoulder, opening)
    bottle = union(body, shoulder, neck) - cavity
    if p.flag("lip", 0.5):
        bottle = union(bottle, Torus(neck_r, wall * 0.7).translate((0, 0, total_h - wall))) - cavity
    return bottle


def _hollow_box(p: _Params) -> SDF:
    sx = p.uniform("length", 0.1, 0.4)
    sy = p.uniform("width", 0.4, 1.0) * sx
    sz = p.uniform("height", 0.3, 1.0) * sx
    wall = p.uniform("wall", 0.045, 0.09) * sx
    rounded = p.flag("rounded", 0.5)
    half = np.array([sx, sy, sz]) / 2
    half = np.maximum(half, 2.5 * wall)
    solid = RoundedBox(half, 0.3 * half.min()) if rounded else Box(half)
    shape = solid.shell(wall)
    if p.flag("lid_seam", 0.5):  # a groove around the box where a lid would sit (still closed)
        seam_z = half[2] * 0.6
        groove = Box((half[0] + 1, half[1] + 1, wall * 0.2)).translate((0, 0, seam_z)) - Box(
            (half[0] - wall * 0.35, half[1] - wall * 0.35, wall)).translate((0, 0, seam_z))
        shape = shape - groove
    return shape.translate((0, 0, half[2]))


# -- generic objects: what no furniture category covers -------------------------------------------
# Balls, blobs, rods, rings, blocks and compounds of primitives: the shapes of toys, tools, stones and
# most small sounding things, drawn wide (aspect ratios, part counts) rather than after any one object.

def _ball(p: _Params) -> SDF:
    r = p.uniform("radius", 0.02, 0.15)
    ry = p.uniform("ratio_y", 0.6, 1.0) * r
    rz = p.uniform("ratio_z", 0.45, 1.0) * r
    style = p.choice("style", ["ellipsoid", "pebble", "capsule"], [0.5, 0.25, 0.25])
    if style == "ellipsoid":
        return Ellipsoid((r, ry, rz))
    if style == "pebble":  # a rounded box: between a cube and a sphere
        half = np.array([r, ry, rz])
        return RoundedBox(half, p.uniform("roundness", 0.4, 0.9) * half.min())
    return Capsule(min(ry, rz), p.uniform("length_ratio", 0.2, 0.8) * r).rotate("y", math.pi / 2)


def _blob(p: _Params) -> SDF:
    """An organic lump: a body and 1-5 lobes (head, limbs) touching it."""
    size = p.uniform("size", 0.05, 0.3)
    body = np.array([1.0, p.uniform("body_y", 0.5, 0.9), p.uniform("body_z", 0.45, 0.9)]) * size / 2
    parts: list[SDF] = [Ellipsoid(body)]
    for k in range(p.integer("lobes", 1, 5)):
        d = p.rng.normal(size=3)
        d[2] = abs(d[2]) if p.flag(f"lobe{k}_up", 0.6) else d[2]
        d /= np.linalg.norm(d) + 1e-9
        radii = np.array([p.uniform(f"lobe{k}_r{a}", 0.22, 0.6) for a in "xyz"]) * body.max()
        at = d * body * p.uniform(f"lobe{k}_reach", 0.6, 0.95)  # the lobe's centre lies inside the body
        parts.append(Ellipsoid(radii).translate(at))
    return union(*parts)


def _rod(p: _Params) -> SDF:
    """A long bar (tool, handle, pen, stick), optionally with a head at one end."""
    length = p.uniform("length", 0.1, 0.5)
    radius = length / p.uniform("slenderness", 3.0, 9.0) / 2
    section = p.choice("section", ["round", "square", "capsule"])
    if section == "round":  # a handle or a pen narrows toward one end
        rod = Cone(radius, radius * p.uniform("taper", 0.55, 1.0), length / 2).rotate("y", math.pi / 2)
    elif section == "square":
        rod = _box((0, 0, 0), (length / 2, radius, radius * p.uniform("flatness", 0.5, 1.0)))
    else:
        rod = Capsule(radius, max(length / 2 - radius, 0.2 * length)).rotate("y", math.pi / 2)
    head = p.choice("head", ["none", "box", "ball", "disc"], [0.3, 0.3, 0.2, 0.2])
    end = (length / 2, 0, 0)
    hr = min(radius * p.uniform("head_ratio", 1.6, 3.0), 0.18 * length)  # a head, not a second body
    if head == "box":
        rod = union(rod, _box(end, (hr * 0.8, hr * p.uniform("head_y", 0.6, 1.6), hr * p.uniform("head_z", 0.6, 1.8))))
    elif head == "ball":
        rod = union(rod, Sphere(hr).translate(end))
    elif head == "disc":
        rod = union(rod, _cyl(end, hr * 1.3, max(radius * 0.6, 0.04 * length), axis="x"))
    return rod


def _ring(p: _Params) -> SDF:
    """A torus (ring, tyre, bangle), round or flattened, with a tube at least 1/8 of its width."""
    major = p.uniform("major_radius", 0.02, 0.15)
    minor = p.uniform("tube_ratio", 0.25, 0.6) * major
    ring = Torus(major, minor)
    if p.flag("flattened", 0.4):
        ring = ring & _box((0, 0, 0), (2 * major, 2 * major, minor * p.uniform("flat_height", 0.45, 0.8)))
    return ring


def _block(p: _Params) -> SDF:
    """A brick, plank, tile or wedge: a box of any proportions down to a tenth, optionally rounded or cut."""
    sx = p.uniform("length", 0.03, 0.4)
    half = np.array([sx, p.uniform("width", 0.1, 1.0) * sx, p.uniform("height", 0.1, 1.0) * sx]) / 2
    style = p.choice("style", ["box", "rounded", "wedge", "studded"], [0.35, 0.25, 0.25, 0.15])
    if style == "rounded":
        return RoundedBox(half, p.uniform("roundness", 0.2, 0.8) * half.min())
    shape: SDF = Box(half)
    if style == "wedge":  # the top cut by a plane sloping down toward +x
        tilt = p.uniform("slope", 0.3, 1.0)
        shape = shape & HalfSpace((tilt * half[2] / half[0], 0, 1), half[2] * p.uniform("cut", 0.0, 0.6))
    elif style == "studded":  # a toy brick: studs on the top face
        nx, ny = p.integer("studs_x", 1, 4), p.integer("studs_y", 1, 2)
        r = min(half[0] / nx, half[1] / ny) * 0.55
        studs = [_cyl((-half[0] + (i + 0.5) * 2 * half[0] / nx, -half[1] + (j + 0.5) * 2 * half[1] / ny,
                       half[2] + r * 0.4), r, r * 0.4) for i in range(nx) for j in range(ny)]
        shape = union(shape, *studs)
    return shape


def _compound(p: _Params) -> SDF:
    """2-5 primitives (boxes, cylinders, balls) grown from each other: toys, tools, fittings."""
    size = p.uniform("size", 0.05, 0.4)
    parts: list[SDF] = []
    anchors = [np.zeros(3)]
    for k in range(p.integer("parts", 2, 5)):
        kind = p.choice(f"part{k}", ["box", "cylinder", "ball"], [0.45, 0.35, 0.2])
        dims = np.array([p.uniform(f"part{k}_{a}", 0.12, 0.5) for a in "xyz"]) * size / 2
        base = anchors[int(p.rng.integers(len(anchors)))]
        d = p.rng.normal(size=3)
        d /= np.linalg.norm(d) + 1e-9
        # closer to the anchor (a part's centre) than the new part's smallest half-extent: the parts touch
        at = base + (d * dims.min() * p.uniform(f"part{k}_offset", 0.3, 0.95) if k else 0)
        angle = p.uniform(f"part{k}_angle", 0.0, math.pi)
        axis = p.choice(f"part{k}_axis", ["x", "y", "z"])
        if kind == "box":
            prim: SDF = Box(dims)
        elif kind == "cylinder":
            prim = Cylinder(dims[0], dims[2] * 1.5)
        else:
            prim = Sphere(dims.mean())
        parts.append(prim.rotate(axis, angle).translate(at))
        anchors.append(at)
    return union(*parts)


@dataclass(frozen=True)
class Category:
    """A registered shape category.

    Attributes:
        name: the category's name (ModelNet10's spelling for its ten classes).
        generator: draws parameters and builds the program in metres, z up.
        size_range_m: typical longest side in metres, for scenes that place the object.
        hollow: "open" (concave: a cavity that can be seen), "closed" (a sealed cavity) or "solid".
        description: one line for ``mov3d shapes list``.
    """

    name: str
    generator: Callable[[_Params], SDF]
    size_range_m: tuple[float, float]
    hollow: str
    description: str


CATEGORIES: dict[str, Category] = {c.name: c for c in [
    Category("bathtub", _bathtub, (1.4, 1.9), "open", "rounded tub with walls, optional rim and claw feet"),
    Category("bed", _bed, (1.9, 2.2), "solid", "frame, mattress, headboard, optional footboard and pillows"),
    Category("chair", _chair, (0.75, 1.1), "solid", "seat, legs/pedestal/sled, panel/slat/frame back, arms"),
    Category("desk", _desk, (1.0, 1.6), "solid", "top on legs or panels, optional drawer pedestal"),
    Category("dresser", _dresser, (0.8, 1.6), "solid", "chest with a grid of drawers, knobs or bars"),
    Category("monitor", _monitor, (0.45, 0.75), "solid", "thin screen with bezel, neck and stand"),
    Category("night_stand", _night_stand, (0.45, 0.7), "open", "small cabinet with drawers, optional open shelf"),
    Category("sofa", _sofa, (0.9, 2.4), "solid", "1-3 seats with cushions, back, arms, legs"),
    Category("table", _table, (0.7, 1.8), "solid", "rectangular/round top on four legs or a pedestal"),
    Category("toilet", _toilet, (0.55, 0.85), "open", "hollow bowl on a pedestal, optional seat and tank"),
    Category("bowl", _bowl, (0.12, 0.3), "open", "thin-walled spherical or flat bowl, optional foot ring"),
    Category("mug", _mug, (0.09, 0.16), "open", "hollow cylinder or tapered cup with a handle"),
    Category("bottle", _bottle, (0.17, 0.36), "open", "hollow body, shoulder and neck, open at the top"),
    Category("hollow_box", _hollow_box, (0.1, 0.4), "closed", "sealed box with an invisible cavity"),
    # generic objects (session 17), after the categories above so that older models' heads keep their labels
    Category("ball", _ball, (0.04, 0.3), "solid", "sphere, ellipsoid, pebble or capsule"),
    Category("blob", _blob, (0.05, 0.35), "solid", "organic lump: a body with 1-5 lobes (toy animals, stones)"),
    Category("rod", _rod, (0.1, 0.5), "solid", "long round or square bar, optionally headed (tools, handles)"),
    Category("ring", _ring, (0.05, 0.35), "solid", "torus, round or flattened (rings, tyres, bangles)"),
    Category("block", _block, (0.03, 0.4), "solid", "brick, plank, tile, wedge or studded toy brick"),
    Category("compound", _compound, (0.05, 0.4), "solid", "2-5 boxes, cylinders and balls grown together"),
]}

GENERIC = ("ball", "blob", "rod", "ring", "block", "compound")  # the families beyond ModelNet10 and vessels


def category_names() -> list[str]:
    return list(CATEGORIES)


def category_ids(names: list[str]) -> np.ndarray:
    """Indices into :func:`category_names` of category names (int64; -1 for a name the package does
    not know, which a loss ignores and a prediction never matches)."""
    index = {name: i for i, name in enumerate(CATEGORIES)}
    return np.array([index.get(c, -1) for c in names], dtype=np.int64)


def get_category(name: str) -> Category:
    try:
        return CATEGORIES[name]
    except KeyError:
        raise UnknownNameError(f"unknown shape category {name!r}; known: {', '.join(CATEGORIES)}") from None


@dataclass
class Shape:
    """A procedural shape in the canonical pose (grid units: the grid cube is [-0.5, 0.5]³).

    Attributes:
        category: category name.
        seed: the seed it was drawn from.
        params: every drawn parameter (metres or ratios, before normalisation).
        sdf: the normalised signed-distance program.
        scale: grid units per metre of the generator's units (``sdf = raw.scale(scale)...``).
        natural_size_m: the generator's longest side in metres (a plausible real size).
    """

    category: str
    seed: int
    params: dict
    sdf: SDF
    scale: float
    natural_size_m: float
    _parts: list[Part] | None = field(default=None, repr=False)

    def voxelize(self, res: int = 32, *, size_m: float | None = None, supersample: int = 4,
                 min_fraction: float = 0.25):
        """Material occupancy as a :class:`~mov3d.shapes.grid.VoxelGrid` of edge ``size_m``
        (default: the shape's natural size)."""
        from mov3d.shapes.grid import VoxelGrid
        from mov3d.shapes.voxelize import voxelize_sdf

        occ = voxelize_sdf(self.sdf, res, supersample=supersample, min_fraction=min_fraction)
        return VoxelGrid(occ, self.natural_size_m if size_m is None else size_m)

    def mesh(self, res: int = 64):
        """Watertight marching-cubes surface in grid units (``trimesh.Trimesh``)."""
        from mov3d.shapes.voxelize import sdf_to_mesh

        return sdf_to_mesh(self.sdf, res)

    def parts(self) -> list[Part]:
        """Primitive parts in grid units, with their roles (see :class:`~mov3d.shapes.sdf.Part`)."""
        if self._parts is None:
            self._parts = self.sdf.parts()
        return self._parts

    def to_dict(self) -> dict:
        return {"category": self.category, "seed": self.seed, "params": dict(self.params),
                "natural_size_m": self.natural_size_m, "hollow": CATEGORIES[self.category].hollow,
                "program": self.sdf.describe()}


def category_stream_key(name: str) -> int:
    """A 64-bit key from the whole of a category's name, which enters every draw's seed so that
    chair 3 and table 3 are unrelated draws (whatever the names share)."""
    import hashlib

    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little")


def make_shape(category: str, seed: int) -> Shape:
    """Draw a shape of ``category`` from ``seed`` (any non-negative int) in the canonical pose."""
    from mov3d.errors import ParameterError
    from mov3d.shapes.voxelize import normalizing_transform, tight_bounds

    cat = get_category(category)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ParameterError(f"seed must be a non-negative integer, got {seed!r}")
    rng = np.random.default_rng([int(seed), category_stream_key(cat.name)])
    params = _Params(rng)
    raw = cat.generator(params)
    lo, hi = tight_bounds(raw, res=96)
    scale, offset = normalizing_transform(lo, hi)
    sdf = raw.scale(scale).translate(offset)
    natural = float((hi - lo).max())
    return Shape(cat.name, int(seed), dict(params), sdf, scale, natural)
