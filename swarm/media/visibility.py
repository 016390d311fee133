"""What a video's views showed: each drone's pixels and the formation's bounding box, frame by frame.

Pure data (numpy only): the render worker fills a :class:`Visibility` per view from MuJoCo's
segmentation render of the drones' geoms; the CLI and the benchmark print :func:`visibility_lines`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MIN_PIXELS", "Visibility", "visibility_lines"]

MIN_PIXELS = 3  # a drone with at least this many pixels of its own geoms counts as visible


@dataclass(frozen=True)
class Visibility:
    """What one view showed, frame by frame.

    ``pixels[k, i]``: pixels of drone i's geoms in the segmentation render of drawn frame
    ``measured[k]``; the bounding box and the camera are recorded in every drawn frame."""

    view: str
    camera: np.ndarray  # (F, 3) m, the camera's position in each drawn frame
    bbox_inside: np.ndarray  # (F,) bool, the drones' bounding box (PAD beyond their centres) inside the frame
    measured: np.ndarray  # (M,) indices of the drawn frames measured by segmentation
    pixels: np.ndarray  # (M, n) pixels of each drone's geoms
    min_pixels: int = MIN_PIXELS

    def drone_share(self) -> np.ndarray:
        """(n,) share of the measured frames in which each drone is visible."""
        if not len(self.pixels):
            return np.full(self.pixels.shape[1], np.nan)
        return (self.pixels >= self.min_pixels).mean(axis=0)

    def share(self) -> float:
        """Share of the measured drone-frames in which the drone is visible."""
        return float((self.pixels >= self.min_pixels).mean()) if self.pixels.size else float("nan")

    def bbox_share(self) -> float:
        return float(self.bbox_inside.mean()) if len(self.bbox_inside) else float("nan")


def visibility_lines(vis: dict, every: int) -> list[str]:
    """One line per view: drone-frames visible (each drone's share) and frames with the bounding box inside."""
    lines = []
    for v in vis.values():
        share = v.drone_share()
        if len(share) <= 10:
            each = " ".join(f"{100 * s:.1f}" for s in share)
        else:
            worst = np.argsort(share, kind="stable")[:3]
            each = "lowest " + ", ".join(f"d{i} {100 * share[i]:.1f}" for i in worst)
        lines.append(
            f"{v.view}: drones visible in {100 * v.share():.1f} % of drone-frames (per drone %: {each}); "
            f"bounding box in frame {100 * v.bbox_share():.1f} % of {len(v.bbox_inside)} frames"
        )
    return lines + [
        f"(visible: >= {MIN_PIXELS} pixels of the drone's geoms in MuJoCo's segmentation render "
        f"of one frame in {every})"
    ]
