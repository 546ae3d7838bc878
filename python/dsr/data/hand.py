"""A parametric 25-keypoint human hand in the wrist frame (docs/conventions.md).

Wrist frame: origin at the wrist, +z toward the middle finger's base, the palm faces +x, +y toward the thumb /
index side. Each finger has five points, base to tip (keypoint index = 5 * finger + point):

- point 0: the finger's carpal base (carpometacarpal region), rigid in the wrist frame;
- points 1..4: for the four fingers MCP, PIP, DIP, tip; for the thumb CMC, MCP, IP, tip.

A finger's shape is set by one closure value c in [0, 1] (0: relaxed open hand, 1: full fist); its joint
flexions are c times per-joint maxima plus a small rest flexion, and a finger curls toward the palm (+x).
"""
from __future__ import annotations

import numpy as np

__all__ = ["HandModel", "DEFAULT_HAND", "FINGERTIP_KEYPOINTS", "hand_keypoints", "canonical_open_hand"]

#: Keypoint indices of the thumb, index, middle and ring fingertips: the four the robot hand tracks.
FINGERTIP_KEYPOINTS = np.array([4, 9, 14, 19])


class HandModel:
    """Bone lengths [m] and joint layout of an adult right hand (about 19 cm wrist to middle tip)."""

    def __init__(self, scale: float = 1.0):
        s = scale
        # carpal bases (point 0) and the first moving joint (point 1) of each finger, wrist frame [m]
        self.base = s * np.array([[0.012, 0.018, 0.012], [0.0, 0.012, 0.025], [0.0, 0.0, 0.027],
                                  [0.0, -0.011, 0.025], [0.0, -0.020, 0.022]])
        self.root = s * np.array([[0.020, 0.030, 0.030], [0.0, 0.024, 0.092], [0.0, 0.0, 0.095],
                                  [0.0, -0.020, 0.089], [0.0, -0.038, 0.080]])
        # three phalanx lengths per finger [m] (thumb: metacarpal, proximal, distal)
        self.lengths = s * np.array([[0.042, 0.032, 0.028], [0.043, 0.025, 0.021], [0.047, 0.029, 0.023],
                                     [0.044, 0.027, 0.022], [0.034, 0.020, 0.020]])
        # rest finger directions (unit, wrist frame): four fingers splay slightly in y, the thumb points out
        splay = np.deg2rad([0.0, 8.0, 0.0, -7.0, -14.0])
        self.direction = np.stack([np.zeros(5), np.sin(splay), np.cos(splay)], -1)
        self.direction[0] = _unit([0.35, 0.75, 0.55])
        # flexion (curl) direction: toward the palm; the thumb curls across the palm toward the little finger
        curl = np.tile([1.0, 0.0, 0.0], (5, 1))
        curl[0] = _unit([0.75, -0.55, 0.35])
        curl -= np.sum(curl * self.direction, -1, keepdims=True) * self.direction
        self.curl = curl / np.linalg.norm(curl, axis=-1, keepdims=True)
        self.rest_flex = np.deg2rad([[10, 8, 5], [8, 10, 6], [8, 10, 6], [9, 11, 7], [10, 12, 8]])
        self.max_flex = np.deg2rad([[35, 45, 55], [80, 95, 65], [82, 98, 67], [80, 96, 65], [78, 92, 62]])


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


DEFAULT_HAND = HandModel()


def hand_keypoints(closure: np.ndarray, hand: HandModel = DEFAULT_HAND) -> np.ndarray:
    """closure (T, 5) or (T,) in [0, 1] (thumb, index, middle, ring, little) -> keypoints (T, 25, 3), wrist frame."""
    c = np.asarray(closure, dtype=np.float64)
    if c.ndim == 1:
        c = np.repeat(c[:, None], 5, axis=1)
    T = c.shape[0]
    flex = hand.rest_flex[None] + c[:, :, None] * hand.max_flex[None]  # (T, 5, 3)
    cum = np.cumsum(flex, axis=-1)  # absolute bend of each phalanx
    seg_dir = (np.cos(cum)[..., None] * hand.direction[None, :, None, :]
               + np.sin(cum)[..., None] * hand.curl[None, :, None, :])  # (T, 5, 3, 3)
    joints = hand.root[None, :, None, :] + np.cumsum(hand.lengths[None, :, :, None] * seg_dir, axis=2)
    kp = np.empty((T, 5, 5, 3))
    kp[:, :, 0] = hand.base[None]
    kp[:, :, 1] = hand.root[None]
    kp[:, :, 2:] = joints
    return kp.reshape(T, 25, 3)


def canonical_open_hand(hand: HandModel = DEFAULT_HAND) -> np.ndarray:
    """(25, 3) the relaxed open hand (closure 0) used as the canonical start configuration."""
    return hand_keypoints(np.zeros((1, 5)), hand)[0]
