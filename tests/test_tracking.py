import numpy as np
import pytest

from mov3d.errors import MovError, ParameterError
from mov3d.tracking.associate import Associator, appearance
from mov3d.tracking.boxes import corners, decode, encode, iou_matrix, make_anchors, nms
from mov3d.tracking.mot import accumulate, match_tracks, summarize
from mov3d.tracking.onsets import assign_onsets, onset_accuracy
from mov3d.tracking.tracks import Track, TrackSet, from_meta, read_mot


def test_iou_by_hand():
    a = [[0, 0, 10, 10]]
    b = [[5, 0, 15, 10], [20, 20, 30, 30], [0, 0, 10, 10], [3, 3, 3, 8]]
    # overlap 5x10 = 50, union 150; disjoint; identical; empty box
    assert np.allclose(iou_matrix(a, b), [[50 / 150, 0.0, 1.0, 0.0]])


def test_nms_keeps_the_best_of_each_cluster():
    boxes = [[0, 0, 10, 10], [1, 0, 11, 10], [50, 50, 60, 60], [0, 1, 10, 11]]
    scores = [0.8, 0.9, 0.7, 0.3]
    assert nms(boxes, scores, 0.5).tolist() == [1, 2]


def test_anchor_encoding_round_trip(rng):
    anchors = make_anchors(128, (8, 16, 32), ((0.1, 0.2), (0.3, 0.4), (0.5, 0.7)))
    assert anchors.shape == ((16 * 16 + 8 * 8 + 4 * 4) * 6, 4)
    boxes = corners(anchors) + rng.uniform(-3, 3, size=(len(anchors), 4))
    boxes[:, 2:] = np.maximum(boxes[:, 2:], boxes[:, :2] + 1)
    assert np.allclose(decode(encode(boxes, anchors), anchors), boxes, atol=1e-3)


def _moving(id_, start, velocity, n, size=20):
    t = Track(id_, label=f"obj{id_ - 1}")
    for f in range(n):
        x, y = np.asarray(start) + f * np.asarray(velocity)
        t.add(f, [x, y, x + size, y + size])
    return t


def test_mot_and_json_round_trip(tmp_path):
    tracks = TrackSet([_moving(1, (0, 0), (2, 1), 5), _moving(2, (50, 50), (-1, 0), 3)], [i / 30 for i in range(5)],
                      (128, 96), "gt")
    tracks.write_mot(tmp_path / "t.txt")
    back = read_mot(tmp_path / "t.txt", tracks.times, tracks.size)
    assert [t.frames for t in back.tracks] == [t.frames for t in tracks.tracks]
    assert np.allclose(back.tracks[0].boxes, tracks.tracks[0].boxes)
    first = (tmp_path / "t.txt").read_text().splitlines()[0]
    assert first.startswith("1,1,0.00,0.00,20.00,20.00,")  # 1-based frame, x, y, w, h
    tracks.write_json(tmp_path / "t.json")
    again = TrackSet.read_json(tmp_path / "t.json")
    assert again.to_dict() == tracks.to_dict()
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(MovError):
        TrackSet.read_json(tmp_path / "bad.json")


def _frame(boxes_colours, size=(120, 160)):
    img = np.zeros((*size, 3), np.uint8)
    for (x0, y0, x1, y1), colour in boxes_colours:
        img[int(y0):int(y1), int(x0):int(x1)] = colour
    return img


@pytest.mark.parametrize("fill", [15, 0])
def test_association_keeps_identities_through_a_crossing_and_an_occlusion(fill):
    # Two objects cross; the red one is missed for 4 frames (occluded) and must come back as itself.
    n = 30
    red = [[10 + 4 * f, 40, 30 + 4 * f, 60] for f in range(n)]
    blue = [[130 - 4 * f, 44, 150 - 4 * f, 64] for f in range(n)]
    assoc = Associator(fill_gaps=fill)
    for f in range(n):
        dets = [(blue[f], (0, 0, 255))] + ([] if 12 <= f < 16 else [(red[f], (255, 0, 0))])
        img = _frame(dets)
        boxes = [b for b, _ in dets]
        assoc.update(f, boxes, [0.9] * len(boxes), [appearance(img, b) for b in boxes])
    tracks = assoc.finish()
    assert len(tracks) == 2
    by_start = {round(t.boxes[0][0]): t for t in tracks}
    red_track, blue_track = by_start[10], by_start[130]
    assert len(blue_track) == n and len(red_track) == (n if fill else n - 4)
    assert all(t.boxes[i][0] < 100 for t in (red_track,) for i in range(5))
    assert red_track.box_at(20)[0] == red[20][0]  # re-identified after the gap
    if fill:  # the gap filled on the line it moves along: exactly where the object was
        assert red_track.frames == list(range(n))
        np.testing.assert_allclose([red_track.box_at(f) for f in range(12, 16)], red[12:16], atol=1e-9)
    else:
        assert red_track.box_at(13) is None


def _two_tracks_then(assoc, boxes, miss_b: int = 0):
    """Tracks A at [0, 0, 20, 20] and B at [14, 0, 34, 20] (frames 0-1, same appearance), B then
    unseen for ``miss_b`` frames; then ``boxes`` in one frame. Returns {track's first box x0: its box
    in that frame}."""
    one = np.ones(1)
    for f in (0, 1):
        assoc.update(f, [[0, 0, 20, 20], [14, 0, 34, 20]], [0.9, 0.9], [one, one])
    for f in range(2, 2 + miss_b):
        assoc.update(f, [[0, 0, 20, 20]], [0.9], [one])
    frame = 2 + miss_b
    assoc.update(frame, boxes, [0.9] * len(boxes), [one] * len(boxes))
    return {round(t.boxes[0][0]): t.box_at(frame) for t in assoc.finish()}


def test_gated_assignment_leaves_a_track_unmatched_rather_than_take_a_worse_pair():
    # A's own box comes back, and a box 12 px left of it that B cannot reach (no overlap). Forced to pair
    # every track, the assignment gives A the left box (IoU 0.25, cost 0.45) and B A's box (IoU 0.18,
    # cost 0.49) rather than leave B unmatched; gated, leaving B unmatched costs max_cost (0.75) < 0.94,
    # so A keeps its own box and the left one starts a track (min_hits 1)
    boxes = [[0, 0, 20, 20], [-12, 0, 8, 20]]
    forced = _two_tracks_then(Associator(min_hits=1, gated=False), boxes)
    assert forced[0] == [-12, 0, 8, 20] and forced[14] == [0, 0, 20, 20]
    gated = _two_tracks_then(Associator(min_hits=1), boxes)
    assert gated[0] == [0, 0, 20, 20] and gated[14] is None and gated[-12] == [-12, 0, 8, 20]
    # a missed track is still re-identified on a box beside where it was (no overlap, centre 22 px away:
    # within one diagonal, 28 px; the same appearance)
    near = [[36, 0, 56, 20]]
    assert _two_tracks_then(Associator(min_hits=1), near, miss_b=3)[14] == near[0]


def test_reid_size_keeps_a_lost_track_off_a_box_of_another_size():
    # B, missed 3 frames, and then a box beside where it was (centre 22 px away, within its diagonal; IoU 0.09;
    # the same appearance) but 4x its area: re-identified as B by default; with reid_size 2 it starts a track
    big = [[26, -10, 66, 30]]
    assert _two_tracks_then(Associator(min_hits=1), big, miss_b=3)[14] == big[0]
    gated = _two_tracks_then(Associator(min_hits=1, reid_size=2.0), big, miss_b=3)
    assert gated[14] is None and gated[26] == big[0]
    # a box of B's own size there is still B's (the gate is on size only)
    assert _two_tracks_then(Associator(min_hits=1, reid_size=2.0), [[36, 0, 56, 20]], miss_b=3)[14] == [36, 0, 56, 20]
    with pytest.raises(ParameterError):
        Associator(reid_size=0.5)


def test_birth_overlap_starts_no_second_track_on_a_tracked_object():
    # a tracked object and, beside its own box, a second one over most of it (IoU 0.6: the object with its
    # shadow): by default a second track; with birth_overlap 0.4 none, while a box apart still starts one
    one = np.ones(1)
    for rule, tracks in ((1.0, 3), (0.4, 2)):
        assoc = Associator(min_hits=1, birth_overlap=rule)
        assoc.update(0, [[0, 0, 20, 20]], [0.9], [one])
        assoc.update(1, [[0, 0, 20, 20], [0, 0, 20, 32], [60, 0, 80, 20]], [0.9] * 3, [one] * 3)
        assert len(assoc.finish()) == tracks, rule
    for bad in (0.0, -0.2, 1.5):
        with pytest.raises(MovError, match="birth_overlap"):
            Associator(birth_overlap=bad)


def test_fill_gaps_interpolates_short_gaps_only():
    from mov3d.tracking.associate import fill_gaps

    t = Track(1)
    for f, box, score in ((0, [0, 0, 10, 10], 0.9), (1, [2, 0, 12, 10], 0.8), (4, [8, 6, 20, 16], 0.7),
                          (30, [0, 0, 5, 5], 0.9)):
        t.add(f, box, score)
    fill_gaps(t, 15)
    assert t.frames == [0, 1, 2, 3, 4, 30]  # the 25-frame gap stays empty
    # hand-worked: a third and two thirds of the way from [2, 0, 12, 10] to [8, 6, 20, 16]
    np.testing.assert_allclose(t.box_at(2), [4, 2, 14.666666666666666, 12], atol=1e-12)
    np.testing.assert_allclose(t.box_at(3), [6, 4, 17.333333333333332, 14], atol=1e-12)
    assert t.scores == [0.9, 0.8, 0.7, 0.7, 0.7, 0.9]
    with pytest.raises(MovError, match="fill_gaps"):
        Associator(fill_gaps=-1)


def test_finish_drops_short_tracks_before_filling():
    assoc = Associator(min_hits=1, fill_gaps=15)
    for f in (0, 10):  # matched twice, 10 frames apart: 11 frames once filled
        assoc.update(f, [[0, 0, 10, 10]], [0.9], [np.ones(1)])
    assert [len(t) for t in assoc.finish(min_frames=3)] == [] and assoc.n_short == 1
    assert [len(t) for t in assoc.finish(min_frames=2)] == [11] and assoc.n_short == 0


def test_clear_mot_perfect_and_swapped():
    gt = TrackSet([_moving(1, (0, 0), (2, 0), 10), _moving(2, (0, 60), (2, 0), 10)], [i / 30 for i in range(10)],
                  (100, 100), "gt")
    assert summarize(accumulate(gt, gt))["mota"] == pytest.approx(1.0)
    # a hypothesis that swaps the two identities half-way: 2 switches
    a, b = Track(1), Track(2)
    for f in range(10):
        top, bottom = gt.tracks[0].boxes[f], gt.tracks[1].boxes[f]
        a.add(f, top if f < 5 else bottom)
        b.add(f, bottom if f < 5 else top)
    row = summarize(accumulate(gt, TrackSet([a, b], gt.times, gt.size)))
    assert row["num_switches"] == 2 and row["mota"] == pytest.approx(1 - 2 / 20)
    assert row["box_iou"] == pytest.approx(1.0)
    assert match_tracks(gt, gt) == {1: "obj0", 2: "obj1"}


def test_clear_mot_over_videos_keeps_each_videos_identities():
    """Two videos, each tracked perfectly, whose hypotheses number the objects the other way round
    from the ground truth in the second: ids restart in every video, so nothing is switched, IDF1 is
    1 and the counts are the two videos' sums (in one shared accumulator the second video's objects
    would continue the first's: two spurious switches and IDF1 0.5)."""
    times = [i / 30 for i in range(10)]
    gt = TrackSet([_moving(1, (0, 0), (2, 0), 10), _moving(2, (0, 60), (2, 0), 10)], times, (100, 100), "gt")
    renumbered = TrackSet([_moving(2, (0, 0), (2, 0), 10), _moving(1, (0, 60), (2, 0), 10)], times, (100, 100))
    row = summarize([accumulate(gt, gt), accumulate(gt, renumbered)])
    assert row["idf1"] == pytest.approx(1.0) and row["num_switches"] == 0 and row["mota"] == pytest.approx(1.0)
    assert row["num_objects"] == 40
    shared = summarize(accumulate(gt, renumbered, accumulate(gt, gt)))  # the old way: one accumulator
    assert shared["num_switches"] == 2 and shared["idf1"] == pytest.approx(0.5)
    # a miss in one video counts once over both
    half = TrackSet([_moving(1, (0, 0), (2, 0), 10)], times, (100, 100))
    row = summarize([accumulate(gt, gt), accumulate(gt, half)])
    assert row["num_misses"] == 10 and row["mota"] == pytest.approx(1 - 10 / 40)
    assert row["idf1"] == pytest.approx(2 * 30 / (40 + 30))
    # box IoU: the mean over every matched box, also when a video has no match at all
    shifted = TrackSet([_moving(1, (0, 1), (2, 0), 10)], times, (100, 100))
    iou = float(iou_matrix(np.asarray(shifted.tracks[0].boxes[:1]), np.asarray(gt.tracks[0].boxes[:1]))[0, 0])
    empty = TrackSet([], times, (100, 100))
    row = summarize([accumulate(gt, shifted), accumulate(gt, empty), accumulate(gt, gt)])
    assert row["box_iou"] == pytest.approx((10 * iou + 20 * 1.0) / 30) and row["num_misses"] == 10 + 20
    with pytest.raises(ParameterError):
        summarize([])


def test_onset_goes_to_the_track_that_changed_direction():
    times = [i / 30 for i in range(30)]
    still = _moving(1, (0, 0), (0, 0), 30)
    bounce = Track(2, label="obj1")
    for f in range(30):  # falls, then bounces at frame 15
        y = 5 * f if f <= 15 else 75 - 5 * (f - 15)
        bounce.add(f, [60, y, 80, y + 20])
    tracks = TrackSet([still, bounce], times, (120, 120))
    (a,) = assign_onsets(tracks, [15 / 30])
    assert a.track_id == 2 and a.confidence > 0.9
    meta = {"objects": [{"name": "obj0", "impacts": []}, {"name": "obj1", "impacts": [{"time_s": 0.5,
                                                                                       "other": "floor"}]}]}
    assert onset_accuracy([a], meta, {1: "obj0", 2: "obj1"})["accuracy"] == 1.0


def test_ground_truth_tracks_from_meta():
    meta = {"n_frames": 3, "fps": 30, "config": {"width": 64, "height": 48},
            "objects": [{"name": "obj0", "boxes": [[0, 0, 5, 5], [0, 0, 0, 0], [1, 1, 6, 6]]}]}
    tracks = from_meta(meta)
    assert tracks.tracks[0].frames == [0, 2] and tracks.size == (64, 48)


def _rings(times, amplitudes, sr=44100, duration=2.5, seed=0):
    """Impacts as a modal model makes them: a few exponentially damped sinusoids from each time."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * sr)) / sr
    y = np.zeros_like(t)
    for t0, a in zip(times, amplitudes, strict=True):
        after = t >= t0
        for f in rng.uniform(800, 6000, 4):
            y[after] += a * np.exp(-30 * (t[after] - t0)) * np.sin(2 * np.pi * f * (t[after] - t0))
    return y.astype(np.float32) + 1e-4 * rng.standard_normal(len(t)).astype(np.float32)


def test_detect_onsets_finds_impacts_at_their_times():
    from mov3d.tracking.onsets import detect_onsets

    times = [0.3, 0.8, 1.4, 2.0]
    found = detect_onsets(_rings(times, [1.0, 0.5, 0.3, 0.2]), 44100)
    assert len(found) == len(times)
    # a detected onset lies within two analysis hops (256 samples) of the impact, never well before it
    lag = found - np.array(times)
    assert np.all(lag > -0.006) and np.all(lag < 0.02), lag
    assert len(detect_onsets(np.zeros(44100, np.float32), 44100)) == 0
    assert len(detect_onsets(np.ones(1000, np.float32), 44100)) == 0  # too short to analyse
    # a stricter peak picking finds a subset: fewer or as many
    strict = detect_onsets(_rings(times, [1.0, 0.5, 0.3, 0.2]), 44100, delta=0.5)
    assert len(strict) <= len(found)


def test_refined_onsets_sit_on_the_impacts():
    """Detected onsets lag an impact by up to two hops; refined, each lies within a window (1.5 ms) of the
    impact sample, even where the one before is still ringing; bad input is refused."""
    from mov3d.errors import ParameterError
    from mov3d.tracking.onsets import detect_onsets, refine_onsets

    times = [0.3, 0.8, 1.4, 2.0]
    y = _rings(times, [1.0, 0.5, 0.3, 0.2])
    found = detect_onsets(y, 44100)
    refined = refine_onsets(y, 44100, found)
    assert len(refined) == len(times) and np.all(np.diff(refined) > 0)
    assert np.abs(refined - np.array(times)).max() < 64 / 44100
    assert np.abs(found - np.array(times)).mean() > np.abs(refined - np.array(times)).mean()
    assert refine_onsets(y, 44100, [0.0001]).tolist() == [0.0001]  # no room to search: kept
    assert refine_onsets(y, 44100, []).size == 0
    with pytest.raises(ParameterError):
        refine_onsets(np.zeros((2, 100)), 44100, [0.1])
    with pytest.raises(ParameterError):
        refine_onsets(y, 44100, [0.1], window=1)


def _impacts_in_noise(rng, n_impacts: int, seconds: float = 3.0) -> np.ndarray:
    """Decaying partials struck at random times and loudness over a quiet noise floor (float32)."""
    t = np.arange(int(seconds * 44100)) / 44100
    y = 1e-3 * rng.standard_normal(len(t))
    for t0, a, f in zip(rng.uniform(0.05, seconds - 0.2, n_impacts), rng.uniform(0.05, 1.0, n_impacts),
                        rng.uniform(200, 6000, n_impacts), strict=True):
        s = t >= t0
        y[s] += a * np.exp(-(t[s] - t0) * rng.uniform(5, 40)) * np.sin(2 * np.pi * f * (t[s] - t0))
    return y.astype(np.float32)


@pytest.mark.parametrize("seed", range(6))
def test_onset_strength_and_peaks_are_librosas(seed):
    """The numpy onset envelope and peak picker against librosa's own (the reference they replace)."""
    from librosa_refs import librosa, reference
    from mov3d.tracking.onsets import detect_onsets, onset_strength, peak_pick

    rng = np.random.default_rng(seed)
    y = _impacts_in_noise(rng, int(rng.integers(1, 12)))
    ref = reference(f"onset_strength_{seed}", lambda: librosa().onset.onset_strength(y=y, sr=44100, hop_length=256))
    ours = onset_strength(y, 44100, hop_length=256)
    assert ours.shape == ref.shape
    # librosa works in float32 here, ours in float64: dB differences of float32 rounding
    assert np.allclose(ours, ref, rtol=1e-4, atol=1e-4 * ref.max())
    env = rng.random(300)  # the picker alone, on one envelope, with librosa's onset_detect windows
    kw = dict(pre_max=5, post_max=1, pre_avg=17, post_avg=18, delta=0.07, wait=int(rng.integers(0, 9)))
    picked = reference(f"peak_pick_{seed}", lambda: librosa().util.peak_pick(env, **kw))
    assert np.array_equal(peak_pick(env, **kw), picked)
    # the whole detector: librosa's onset_detect on librosa's envelope finds the same onsets (float32
    # rounding could move a peak that ties within 1e-4; none of these signals has one)
    frames = reference(f"onset_detect_{seed}", lambda: librosa().onset.onset_detect(
        onset_envelope=ref, sr=44100, hop_length=256, wait=8, delta=0.1))
    assert len(frames) and np.allclose(detect_onsets(y, 44100), frames * 256 / 44100)


def test_peak_pick_bad_input():
    from mov3d.errors import ParameterError
    from mov3d.tracking.onsets import peak_pick

    with pytest.raises(ParameterError):
        peak_pick(np.zeros((3, 3)), pre_max=1, post_max=1, pre_avg=1, post_avg=1, delta=0.1, wait=0)
    with pytest.raises(ParameterError):
        peak_pick(np.zeros(10), pre_max=1, post_max=0, pre_avg=1, post_avg=1, delta=0.1, wait=0)


def test_miss_phases_by_hand():
    """An object in frames 0-9 covered in 2-4 and 6-7 (and a box elsewhere in 8): 2 missed before,
    1 in the gap, 2 after; a second object never covered: 3 never."""
    from benchmarks.tracking import miss_phases

    a = Track(1, list(range(10)), [[0, 0, 10, 10]] * 10)
    b = Track(2, [0, 1, 2], [[50, 50, 60, 60]] * 3)
    hyp = Track(1, [2, 3, 4, 6, 7, 8], [[0, 0, 10, 10]] * 5 + [[30, 30, 40, 40]])
    times = [i / 30 for i in range(10)]
    phases = miss_phases(TrackSet([a, b], times, (64, 64)), TrackSet([hyp], times, (64, 64)))
    assert phases == {"never": 3, "before": 2, "gap": 1, "after": 2}


def test_min_cost_assignment_is_scipys():
    """The association's own Hungarian method against scipy's on random rectangular matrices, with
    forbidden pairs and ties: the same number of pairs and the same total cost, each row and column once."""
    from scipy.optimize import linear_sum_assignment

    from mov3d.errors import ParameterError
    from mov3d.tracking.associate import INVALID, min_cost_assignment

    rng = np.random.default_rng(0)
    for _ in range(300):
        r, c = (int(v) for v in rng.integers(0, 9, 2))
        cost = rng.random((r, c))
        if rng.random() < 0.3:
            cost = np.where(rng.random((r, c)) < 0.3, INVALID, cost)
        if rng.random() < 0.3:
            cost = np.round(cost * 3)  # ties
        ref, ours = linear_sum_assignment(cost), min_cost_assignment(cost)
        assert len(ours[0]) == len(ref[0]) == min(r, c)
        assert np.isclose(cost[ours].sum(), cost[ref].sum())
        assert len(set(ours[0].tolist())) == len(ours[0]) and len(set(ours[1].tolist())) == len(ours[1])
        assert np.all(np.diff(ours[0]) > 0)
    with pytest.raises(ParameterError):
        min_cost_assignment(np.array([[0.0, np.inf]]))


def test_stitch_joins_a_broken_track_and_nothing_else():
    """A box falling 10 px a frame, lost for 2 frames (track 1 ends at frame 4, track 2 starts at 7 where
    the fall puts it): joined into one. A track far away, and one that starts before the first ends,
    stay apart."""
    from mov3d.tracking.associate import stitch_tracks

    def falling(frames):
        return [[50, 10 * f, 70, 10 * f + 20] for f in frames]

    first = Track(1, [0, 1, 2, 3, 4], falling(range(5)), [0.9] * 5)
    second = Track(2, [7, 8, 9], falling([7, 8, 9]), [0.8] * 3)
    far = Track(3, [6, 7, 8], [[200, 0, 220, 20]] * 3, [0.9] * 3)
    parallel = Track(4, [2, 3, 4, 5, 6], [[120, 40, 140, 60]] * 5, [0.9] * 5)
    out = stitch_tracks([first, second, far, parallel])
    assert len(out) == 3
    joined = next(t for t in out if t.frames[0] == 0)
    assert joined.frames == [0, 1, 2, 3, 4, 7, 8, 9] and joined.boxes[-1] == [50, 90, 70, 110]
    assert joined.scores == [0.9] * 5 + [0.8] * 3
    assert sorted(len(t) for t in out) == [3, 5, 8]
    # too long a gap: apart
    late = Track(2, [12, 13], falling([12, 13]), [0.8] * 2)
    assert len(stitch_tracks([first, late])) == 2
    # the inputs are not changed
    assert first.frames == [0, 1, 2, 3, 4]


def test_tracks_of_every_other_frame_come_back_on_every_frame():
    from mov3d.tracking.trackers import _every_frame

    a = Track(1, [0, 1, 2, 4], [[0, 0, 10, 10], [2, 0, 12, 10], [4, 0, 14, 10], [8, 0, 18, 10]], [0.9, 0.8, 0.7, 0.6])
    b = Track(2, [1, 2], [[0, 0, 4, 4], [2, 2, 6, 6]], [0.5, 0.5])
    # kept frames 0, 2, 4, 6, 8 of a 10-frame video: a's kept frames 0, 1, 2, 4 are video frames 0, 2, 4, 8
    out = _every_frame([a, b], 2, 10)
    assert out[0].frames == [0, 1, 2, 3, 4, 8, 9]  # 1 and 3 interpolated; 5-7 a gap (kept frame 3 missing)
    assert out[0].boxes[1] == [1, 0, 11, 10] and out[0].boxes[3] == [3, 0, 13, 10]
    assert out[0].boxes[-1] == out[0].boxes[-2] == [8, 0, 18, 10]  # alive at the end: held to frame 9
    assert out[1].frames == [2, 3, 4] and out[1].boxes[1] == [1, 1, 5, 5]  # ends before the end: no hold
    same = Track(3, [0, 1], [[0, 0, 1, 1]] * 2, [1, 1])
    assert _every_frame([same], 1, 2)[0].frames == [0, 1]


def test_changed_frames_by_block_means():
    from mov3d.tracking.trackers import changed_frames

    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, (64, 64, 3)).astype(np.uint8)
    frames = [base]
    # noise of ±2: a block's mean |noise| is ~1.2 (1.2 ± 0.03 over 768 draws) < 2 (still)
    frames.append(np.clip(base.astype(int) + rng.integers(-2, 3, base.shape), 0, 255).astype(np.uint8))
    moved = base.copy()
    moved[20:24, 20:24] = 255 - moved[20:24, 20:24]  # a 4x4 object: its block's mean changes by ~8 (changed)
    frames.append(moved)
    frames.append(moved.copy())  # the same picture as the new reference (still)
    one_px = moved.copy()
    one_px[40, 40] = 255 - one_px[40, 40]  # one pixel: at most 255/256 of a block mean (still, as documented)
    frames.append(one_px)
    changed, ref, run = changed_frames(np.stack(frames), None, 2.0)
    assert changed.tolist() == [True, False, True, False, False] and np.array_equal(ref, frames[2]) and run == 2
    # a slow drift of 1 grey level a frame against the reference, not the frame before: changed once past 2
    drift = np.stack([np.clip(base.astype(int) + k, 0, 255).astype(np.uint8) for k in range(1, 5)])
    # (pixels of 252+ saturate and drift less: 1.6% of them, a block's mean drift stays within 0.05 of k)
    changed, _, _ = changed_frames(drift, base, 2.0)
    assert changed.tolist() == [False, False, True, False]
    # max_run: the same picture 7 times, at most 2 unchanged in a row, counting the 1 before these frames
    changed, _, run = changed_frames(np.stack([base] * 7), base, 2.0, max_run=2, run=1)
    assert changed.tolist() == [False, True, False, False, True, False, False] and run == 2


def test_chunk_patches_are_made_for_the_frames_asked_for_and_equal_the_whole_chunks():
    from mov3d.tracking.audio import clip_reference, patches_at
    from mov3d.tracking.trackers import ChunkPatches, _detected

    rng = np.random.default_rng(3)
    sr = 44100
    audio = (rng.standard_normal(sr) * np.exp(-np.arange(sr) / 4000.0)).astype(np.float32)  # one decaying burst
    times = np.arange(12) / 30.0
    ref = clip_reference(audio, sr)
    whole = patches_at(audio, sr, times, ref)
    lazy = ChunkPatches(audio, times, ref)
    mask = np.zeros(12, bool)
    mask[[0, 3, 4, 11]] = True
    assert len(lazy) == 12 and np.array_equal(lazy[:], whole)
    assert np.array_equal(lazy[mask], whole[mask]) and np.array_equal(lazy[[5]], whole[[5]])
    assert whole[0].std() > 0  # the burst is heard at the first frames: the patches are not all alike

    seen = []

    class Detector:  # records the patches it is given for the frames it runs on
        def detect(self, inputs, patches, size, score_threshold):
            seen.append(patches)
            return [(np.zeros((0, 4)), np.zeros(0)) for _ in inputs]

    pictures = np.stack([np.full((32, 32, 3), 10 if f < 6 else 60, np.uint8) for f in range(12)])
    chunk = (list(times), [None] * 12, pictures, lazy)
    list(_detected(iter([chunk]), Detector(), audio, (32, 32), 0.5, still_run=0))
    assert len(seen) == 1 and np.array_equal(seen[0], whole[[0, 6]])  # the two frames whose picture changed


def test_detected_runs_the_detector_on_changed_frames_only():
    from mov3d.tracking.trackers import CHUNK, _detected

    calls = []

    class Detector:  # a box whose x0 is the frame's mean grey level: which frame a detection came from
        def detect(self, inputs, patches, size, score_threshold):
            calls.append(len(inputs))
            return [(np.array([[float(f.mean()), 0, 10, 10]]), np.array([0.9])) for f in inputs]

    n = CHUNK + 8  # two chunks: the reference carries over from the first to the second
    levels = [10] * 5 + [50] * (n - 5)  # the picture changes once, at frame 5
    inputs = np.stack([np.full((32, 32, 3), v, np.uint8) for v in levels])
    chunks = [(list(range(a, b)), [None] * (b - a), inputs[a:b], np.zeros((b - a, 64, 25), np.float32))
              for a, b in ((0, CHUNK), (CHUNK, n))]
    out = [d for _, _, dets in _detected(iter(chunks), Detector(), None, (32, 32), 0.5, still_run=0) for d in dets]
    assert calls == [2] and [d[0][0, 0] for d in out] == [float(v) for v in levels]
    calls.clear()
    out = [d for _, _, dets in _detected(iter(chunks), Detector(), None, (32, 32), 0.5, still_diff=0) for d in dets]
    assert calls == [CHUNK, 8] and [d[0][0, 0] for d in out] == [float(v) for v in levels]
