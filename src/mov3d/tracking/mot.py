"""Tracking quality: CLEAR-MOT metrics (MOTA, MOTP, IDF1, ID switches) computed by ``motmetrics``
against ground-truth tracks, plus the mean IoU of matched boxes. Distances are 1 - IoU with matches
refused below IoU 0.5 (the MOTChallenge convention)."""

from __future__ import annotations

import numpy as np

from mov3d.errors import ParameterError
from mov3d.tracking.boxes import iou_matrix
from mov3d.tracking.tracks import TrackSet, boxes_per_frame


def accumulate(gt: TrackSet, hyp: TrackSet, acc=None, *, min_iou: float = 0.5):
    """Add one video to a ``motmetrics.MOTAccumulator`` (a new one when ``acc`` is None). One
    accumulator holds one video: track ids restart in every video, so two videos in one accumulator
    would be one long video in which object 1 of the first and object 1 of the second are the same
    identity (spurious ID switches at the joint, IDF1 rewarding the numbering); pass the videos'
    accumulators to :func:`summarize` as a list instead."""
    import motmetrics as mm

    acc = acc if acc is not None else mm.MOTAccumulator(auto_id=True)
    gt_frames, hyp_frames = boxes_per_frame(gt), boxes_per_frame(hyp)
    n = gt.n_frames
    hyp_frames += [([], np.zeros((0, 4)))] * max(0, n - len(hyp_frames))
    for f in range(n):
        g_ids, g = gt_frames[f]
        h_ids, h = hyp_frames[f]
        dist = 1.0 - iou_matrix(g, h)
        dist[dist > 1.0 - min_iou] = np.nan
        acc.update(g_ids, h_ids, dist)
    return acc


def summarize(acc) -> dict:
    """CLEAR-MOT and IDF1 of one accumulator, or over a list of them (one per video, each video's
    identities its own: ``motmetrics``' overall row, whose counts are the videos' sums and whose IDF1
    comes from the summed identity matches)."""
    import motmetrics as mm

    mh = mm.metrics.create()
    metrics = ["mota", "motp", "idf1", "num_switches", "num_false_positives", "num_misses", "num_objects",
               "num_detections"]
    accs = list(acc) if isinstance(acc, (list, tuple)) else [acc]
    if not accs:
        raise ParameterError("summarize needs at least one accumulator")
    names = [str(i) for i in range(len(accs))]
    table = mh.compute_many(accs, metrics=metrics, names=names, generate_overall=True)
    row = {k: float(table.loc["OVERALL", k]) for k in metrics}
    # the mean IoU of matched boxes over all matches: motmetrics' overall MOTP is NaN as soon as one
    # video has no match (its NaN times 0 matches), so it is weighed here from the videos that have some
    per_video = table.loc[names]
    matched = per_video["num_detections"].to_numpy(float)
    motp = per_video["motp"].to_numpy(float)
    has = matched > 0
    row["box_iou"] = 1.0 - float(np.sum(motp[has] * matched[has]) / matched[has].sum()) if has.any() else 0.0
    row.pop("motp")
    row.pop("num_detections")
    return row


def match_tracks(gt: TrackSet, hyp: TrackSet, min_iou: float = 0.5) -> dict[int, str]:
    """Each hypothesis track id -> the label of the ground-truth track it overlaps most often."""
    votes: dict[int, dict[str, int]] = {}
    gt_frames, hyp_frames = boxes_per_frame(gt), boxes_per_frame(hyp)
    labels = {t.id: t.label for t in gt.tracks}
    for f in range(min(len(gt_frames), len(hyp_frames))):
        (g_ids, g), (h_ids, h) = gt_frames[f], hyp_frames[f]
        if not len(g) or not len(h):
            continue
        iou = iou_matrix(h, g)
        for i, hid in enumerate(h_ids):
            j = int(iou[i].argmax())
            if iou[i, j] >= min_iou:
                votes.setdefault(hid, {}).setdefault(labels[g_ids[j]], 0)
                votes[hid][labels[g_ids[j]]] += 1
    return {hid: max(v, key=v.get) for hid, v in votes.items()}
