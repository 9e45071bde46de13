"""Frame-to-frame association of detections into tracks (tracking by detection).

Each frame, the live tracks' boxes are predicted with a constant-velocity model, and detections are
assigned to tracks by the Hungarian method (:func:`min_cost_assignment`, the result of
:func:`scipy.optimize.linear_sum_assignment` without importing scipy.optimize) on a cost
mixing box overlap and appearance (a colour histogram of the box, compared by the Hellinger
distance); a pair dearer than ``max_cost`` is priced as leaving both unmatched (``gated``). Birth: an
unmatched detection starts a tentative track, confirmed after ``min_hits`` consecutive matches.
Death: a track unmatched for ``max_age`` frames ends. Re-identification: a track missed for a few
frames (an occlusion) stays in the assignment with its predicted box; when the overlap is small it
may still be matched by appearance, if its centre is near.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mov3d.errors import ParameterError
from mov3d.tracking.boxes import iou_matrix
from mov3d.tracking.tracks import Track

INVALID = 1e6


def min_cost_assignment(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A minimum-cost one-to-one assignment of the rows and columns of a finite (R, C) cost matrix,
    ``min(R, C)`` pairs as ``(rows, cols)`` with rows increasing: the Hungarian method with
    potentials and shortest augmenting paths (Kuhn-Munkres, O(n² m)). The same total cost as
    :func:`scipy.optimize.linear_sum_assignment` (tested); written out because importing
    scipy.optimize costs ~0.3 s of a cold ``mov3d reconstruct``, and per-frame matrices are small."""
    cost = np.asarray(cost, np.float64)
    if cost.ndim != 2:
        raise ParameterError(f"cost must be a 2-D matrix, got shape {cost.shape}")
    if not np.all(np.isfinite(cost)):
        raise ParameterError("cost must be finite (use a large number for forbidden pairs)")
    transposed = cost.shape[0] > cost.shape[1]
    a = cost.T if transposed else cost  # n rows <= m columns
    n, m = a.shape
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    u, v = np.zeros(n + 1), np.zeros(m + 1)
    owner = np.zeros(m + 1, np.int64)  # owner[j]: the row (1-based) holding column j; column 0 is virtual
    way = np.zeros(m + 1, np.int64)
    for i in range(1, n + 1):
        owner[0], j0 = i, 0
        minv = np.full(m + 1, np.inf)
        used = np.zeros(m + 1, bool)
        while True:
            used[j0] = True
            i0 = owner[j0]
            free = ~used[1:]
            reduced = a[i0 - 1] - u[i0] - v[1:]
            better = free & (reduced < minv[1:])
            minv[1:][better] = reduced[better]
            way[1:][better] = j0
            candidates = np.where(free, minv[1:], np.inf)
            j1 = int(np.argmin(candidates)) + 1
            delta = candidates[j1 - 1]
            u[owner[used]] += delta
            v[used] -= delta
            minv[1:][free] -= delta
            j0 = j1
            if owner[j0] == 0:
                break
        while j0:  # augment along the path
            j1 = way[j0]
            owner[j0] = owner[j1]
            j0 = j1
    cols = np.flatnonzero(owner[1:])
    rows = owner[1:][cols] - 1
    if transposed:
        rows, cols = cols, rows
    order = np.argsort(rows)
    return rows[order].astype(np.int64), cols[order].astype(np.int64)


def appearance(rgb: np.ndarray, box, bins: int = 8) -> np.ndarray:
    """A unit-norm square-root colour histogram (``3 * bins``) of the box's pixels."""
    h, w = rgb.shape[:2]
    x0, y0, x1, y1 = (int(round(v)) for v in box)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 <= x0 or y1 <= y0:
        return np.zeros(3 * bins)
    patch = rgb[y0:y1, x0:x1].reshape(-1, 3).astype(np.int64)
    hist = np.concatenate([np.bincount(patch[:, c] * bins // 256, minlength=bins) for c in range(3)]).astype(float)
    hist = np.sqrt(hist / max(hist.sum(), 1))
    return hist / max(np.linalg.norm(hist), 1e-9)


@dataclass
class _State:
    track: Track
    box: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(4))
    feature: np.ndarray | None = None
    hits: int = 1
    misses: int = 0
    confirmed: bool = False
    last_frame: int = 0


class Associator:
    """Online association. ``update(frame, boxes, scores, features)`` once per frame (in order);
    ``finish()`` returns the confirmed tracks.

    Args:
        min_hits: consecutive matches that confirm a new track.
        max_age: frames a track may go unmatched before it ends.
        iou_weight: weight of (1 - IoU) in the cost; appearance distance has ``1 - iou_weight``.
        max_cost: assignments costlier than this are refused.
        reid_distance: a missed track may be matched with no overlap when the detection's centre is
            within this many box diagonals of the predicted centre (and appearance agrees).
        gated: a pair dearer than ``max_cost`` is priced at ``max_cost`` in the assignment (what leaving
            its track and its detection unmatched costs), so that the assignment never takes a worse pair
            elsewhere to avoid a refused one (False: the assignment pairs every track it can, refused pairs
            at a prohibitive cost, and drops the refused ones after, as before session 23: on the demo's
            scene a live track gave its own box to a lost one and took a static distractor's;
            ``python -m benchmarks tracking ... --associator gated=false``).
        reid_size: a missed track is matched with no overlap only to a detection whose box area is within
            this factor of its predicted box's (either way): an object's box does not grow or shrink
            several-fold while the detector misses it for a few frames, and a box far from the lost
            one and of another size is another thing (0, the default: no such gate). Off because it did not
            pay (session 25, fused tracker, ``--associator reid_size=2``): MOTA 0.736 -> 0.736 on (a), 0.722 ->
            0.712 on (b) (74 more misses: lost tracks it kept from coming back), 0.558 / 0.336 / 0.465 -> 0.561 /
            0.321 / 0.467 on the pybullet sets; on `mov3d demo`'s scene it ends the box's first track where
            it jumped to a distractor, but the box's second track (born beside the first) stays.
        birth_score: the least detection score that starts a track.
        birth_overlap: an unmatched detection whose IoU with a live confirmed track's box (its last
            matched one) is at least this starts no track (a second box on an object already tracked:
            the object with its shadow, then without; 1, the default: no such rule). Off because it did not
            pay overall: at 0.4 the fused tracker's MOTA went 0.736 -> 0.748 on (a) (false positives 321 ->
            243), 0.722 -> 0.721 on (b), 0.558 / 0.336 / 0.465 -> 0.546 / 0.329 / 0.465 on the pybullet sets
            (more misses where two objects overlap); it mends `mov3d demo`'s scene, whose box was tracked
            twice.
        fill_gaps: in :meth:`finish`, a track's frames without a match between two matched ones (a
            gap of at most this many frames: the detector missed the object, or it was occluded)
            get the box linearly interpolated between the two, with the lower of their scores
            (0, the default: leave gaps empty). Offline, like the interpolation of MOT benchmarks'
            trackers. Off by default because it did not pay here: with ``fill_gaps=15`` the fused
            tracker on 30 random-look scenes lost 49 fewer object-frames but made 78 more false
            positives (MOTA 0.514 -> 0.508; ``python -m benchmarks tracking ... --associator
            fill_gaps=15``): the misses are objects the detector never sees, not gaps in tracks.
    """

    def __init__(self, *, min_hits: int = 2, max_age: int = 15, iou_weight: float = 0.6, max_cost: float = 0.75,
                 reid_distance: float = 1.0, birth_score: float = 0.6, max_appearance: float = 0.35,
                 fill_gaps: int = 0, gated: bool = True, birth_overlap: float = 1.0, reid_size: float = 0.0):
        self.min_hits, self.max_age, self.iou_weight = min_hits, max_age, iou_weight
        self.max_cost, self.reid_distance, self.birth_score = max_cost, reid_distance, birth_score
        self.max_appearance = max_appearance
        if not 0 < birth_overlap <= 1:
            raise ParameterError(f"birth_overlap must be an IoU in (0, 1] (1: off), got {birth_overlap!r}")
        self.gated, self.birth_overlap = bool(gated), float(birth_overlap)
        if not (reid_size == 0 or reid_size >= 1):
            raise ParameterError(f"reid_size must be an area ratio >= 1 (0: off), got {reid_size!r}")
        self.reid_size = float(reid_size)
        if not isinstance(fill_gaps, int) or fill_gaps < 0:
            raise ParameterError(f"fill_gaps must be a count of frames >= 0, got {fill_gaps!r}")
        self.fill_gaps = fill_gaps
        self.n_short = 0  # tracks the last finish() dropped as too short
        self.n_joined = 0  # broken tracks the last finish() joined to the track they continue
        self.live: list[_State] = []
        self.done: list[_State] = []
        self.next_id = 1

    def _predict(self, s: _State, frame: int) -> np.ndarray:
        return s.box + s.velocity * (frame - s.last_frame)

    def cost_matrix(self, frame: int, boxes: np.ndarray, features: list[np.ndarray]) -> np.ndarray:
        if not self.live or not len(boxes):
            return np.zeros((len(self.live), len(boxes)))
        pred = np.stack([self._predict(s, frame) for s in self.live])
        iou = iou_matrix(pred, boxes)
        app = np.ones_like(iou)
        for i, s in enumerate(self.live):
            if s.feature is not None:
                for j, f in enumerate(features):
                    app[i, j] = np.sqrt(max(0.0, 1.0 - float(s.feature @ f)))  # Hellinger-like, in [0, 1]
        cost = self.iou_weight * (1 - iou) + (1 - self.iou_weight) * app
        centre_p = (pred[:, None, :2] + pred[:, None, 2:]) / 2
        centre_d = (boxes[None, :, :2] + boxes[None, :, 2:]) / 2
        diag = np.linalg.norm(pred[:, 2:] - pred[:, :2], axis=1)[:, None]
        near = np.linalg.norm(centre_p - centre_d, axis=2) <= self.reid_distance * np.maximum(diag, 1.0)
        missed = np.array([s.misses > 0 for s in self.live])[:, None]
        if self.reid_size:
            area_p = np.prod(np.maximum(pred[:, 2:] - pred[:, :2], 1e-6), axis=1)[:, None]
            area_d = np.prod(np.maximum(boxes[:, 2:] - boxes[:, :2], 1e-6), axis=1)[None, :]
            near &= np.maximum(area_p / area_d, area_d / area_p) <= self.reid_size
        allowed = (iou > 0.1) | (missed & near & (app <= self.max_appearance))
        return np.where(allowed & (app <= max(self.max_appearance * 2, 0.5)), cost, INVALID)

    def update(self, frame: int, boxes, scores, features: list[np.ndarray] | None = None,
               can_birth=None) -> None:
        """One frame's detections. ``can_birth``: per detection, whether it may start a track (None:
        all may, given ``birth_score``); the others can only continue live tracks."""
        boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
        scores = np.asarray(scores, np.float64).reshape(-1)
        can_birth = np.ones(len(boxes), bool) if can_birth is None else np.asarray(can_birth, bool).reshape(-1)
        features = features if features is not None else [np.zeros(1)] * len(boxes)
        cost = self.cost_matrix(frame, boxes, features)
        matched_t, matched_d = set(), set()
        if cost.size:
            rows, cols = min_cost_assignment(np.minimum(cost, self.max_cost + 1e-6) if self.gated else cost)
            for r, c in zip(rows, cols, strict=True):
                if cost[r, c] <= self.max_cost:
                    self._match(self.live[r], frame, boxes[c], scores[c], features[c])
                    matched_t.add(r)
                    matched_d.add(c)
        survivors = []
        for i, s in enumerate(self.live):
            if i not in matched_t:
                s.misses += 1
                if not s.confirmed:
                    s.hits = 0
                if (not s.confirmed and s.misses > 0) or s.misses > self.max_age:
                    if s.confirmed:
                        self.done.append(s)
                    continue
            survivors.append(s)
        self.live = survivors
        crowded = np.zeros(len(boxes), bool)
        if self.birth_overlap < 1 and len(boxes):
            tracked = [s.box for s in self.live if s.confirmed]
            if tracked:
                crowded = iou_matrix(boxes, np.stack(tracked)).max(axis=1) >= self.birth_overlap
        for j in range(len(boxes)):
            if j not in matched_d and scores[j] >= self.birth_score and can_birth[j] and not crowded[j]:
                t = Track(self.next_id)
                self.next_id += 1
                t.add(frame, boxes[j], scores[j])
                self.live.append(_State(t, boxes[j].copy(), feature=features[j], last_frame=frame,
                                        confirmed=self.min_hits <= 1))

    def _match(self, s: _State, frame: int, box: np.ndarray, score: float, feature: np.ndarray) -> None:
        gap = max(frame - s.last_frame, 1)
        s.velocity = 0.5 * s.velocity + 0.5 * (box - s.box) / gap
        s.box, s.last_frame, s.misses = box.copy(), frame, 0
        s.feature = feature if s.feature is None else _unit(0.8 * s.feature + 0.2 * feature)
        s.hits += 1
        s.confirmed = s.confirmed or s.hits >= self.min_hits
        s.track.add(frame, box, score)

    def finish(self, min_frames: int = 1, stitch: bool = False) -> list[Track]:
        """The confirmed tracks, ids 1.. in order of appearance; with ``stitch``, broken pieces are first
        joined (:func:`stitch_tracks`, counted in ``self.n_joined``); those matched in fewer than
        ``min_frames`` frames are dropped (counted in ``self.n_short``) before gaps are filled."""
        tracks = [s.track for s in self.done + [s for s in self.live if s.confirmed]]
        if stitch:
            joined = stitch_tracks(tracks)
            self.n_joined, tracks = len(tracks) - len(joined), joined
        kept = [t for t in tracks if len(t) >= min_frames]
        self.n_short = len(tracks) - len(kept)
        tracks = kept
        if self.fill_gaps:
            tracks = [fill_gaps(t, self.fill_gaps) for t in tracks]
        tracks.sort(key=lambda t: (t.frames[0], t.id))
        for new_id, t in enumerate(tracks, 1):  # ids 1.. in order of appearance
            t.id = new_id
        return tracks


def stitch_tracks(tracks: list[Track], *, max_gap: int = 3, max_overlap: int = 2, reach: float = 1.0) -> list[Track]:
    """Join the pieces of one object's track broken where the association lost it (a fast fall, a
    bounce): track ``b`` continues track ``a`` when it starts at most ``max_gap`` frames after ``a``
    ends (or overlaps ``a``'s last ``max_overlap`` frames) and its first box's centre lies within
    ``reach`` box diagonals of where ``a``'s last velocity puts it. Closest pairs first; ``b``'s boxes
    win where the two overlap. Returns the tracks, ids 1.. in order of appearance."""
    out = [Track(t.id, list(t.frames), [list(b) for b in t.boxes], list(t.scores), t.label) for t in tracks]
    while True:
        best = None
        for a in out:
            if len(a) < 2:
                continue
            fa = a.frames[-1]
            ba, bp = np.asarray(a.boxes[-1], float), np.asarray(a.boxes[-2], float)
            v = (ba - bp) / max(a.frames[-1] - a.frames[-2], 1)
            diag = max(float(np.linalg.norm(ba[2:] - ba[:2])), 1.0)
            for b in out:
                if b is a or not len(b):
                    continue
                fb = b.frames[0]
                if not -max_overlap <= fb - fa <= max_gap or b.frames[-1] <= fa:
                    continue
                if fb <= a.frames[0]:
                    continue
                pred = ba + v * (fb - fa)
                dist = float(np.linalg.norm((pred[:2] + pred[2:]) / 2 - (np.asarray(b.boxes[0][:2]) +
                                                                         np.asarray(b.boxes[0][2:])) / 2)) / diag
                if dist <= reach and (best is None or dist < best[0]):
                    best = (dist, a, b)
        if best is None:
            break
        _, a, b = best
        keep = [i for i, f in enumerate(a.frames) if f < b.frames[0]]
        a.frames = [a.frames[i] for i in keep] + b.frames
        a.boxes = [a.boxes[i] for i in keep] + b.boxes
        a.scores = [a.scores[i] for i in keep] + b.scores
        out.remove(b)
    out.sort(key=lambda t: (t.frames[0], t.id))
    for new_id, t in enumerate(out, 1):
        t.id = new_id
    return out


def fill_gaps(track: Track, max_gap: int) -> Track:
    """``track`` with every gap of 1..``max_gap`` frames between two of its frames filled by boxes
    linearly interpolated between theirs (score: the lower of the two); longer gaps stay empty."""
    frames, boxes, scores = [], [], []
    for i, f in enumerate(track.frames):
        if i:
            f0, gap = track.frames[i - 1], f - track.frames[i - 1] - 1
            if 0 < gap <= max_gap:
                b0, b1 = np.asarray(track.boxes[i - 1]), np.asarray(track.boxes[i])
                for g in range(1, gap + 1):
                    w = g / (gap + 1)
                    frames.append(f0 + g)
                    boxes.append(((1 - w) * b0 + w * b1).tolist())
                    scores.append(min(track.scores[i - 1], track.scores[i]))
        frames.append(f)
        boxes.append(list(track.boxes[i]))
        scores.append(track.scores[i])
    track.frames, track.boxes, track.scores = frames, boxes, scores
    return track


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(np.linalg.norm(v), 1e-9)

