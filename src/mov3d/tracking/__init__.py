"""Tracking: finding and following each sounding object of a video (the stage before 3D-MOV).

``boxes`` (IoU, NMS, anchors) -> ``detector`` (AVOT-style audio-visual SSD) -> ``associate``
(Hungarian assignment into tracks) -> ``trackers.track_video`` (gt | avot | avot-noaudio | opencv)
-> ``tracks.TrackSet`` (MOTChallenge text and JSON) -> ``inputs.track_inputs`` (per-object crops and
spectrogram patches for the model); ``onsets`` ties each impact sound to a track; ``evaluate``
computes CLEAR-MOT metrics; ``train`` fits the detector on generated scenes.
"""
