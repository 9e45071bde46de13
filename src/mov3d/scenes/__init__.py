"""Scenes: MuJoCo scenes of falling, colliding objects, their video, sounds and ground truth."""
