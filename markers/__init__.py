"""Measured goals: the object's ArUco markers, their detection and the box's pose over time.

object.py describes the box and which marker sits on which face (from session.json); detect.py
finds the markers in a colour frame; pose.py turns detections into the box centre in the
skeleton's camera space and finds where it rested before it was lifted and after release.
"""
