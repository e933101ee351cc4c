"""Both simulated eyes drawn at once: the right eye in a worker process while this one draws the left.

The simulated cameras render each eye on its own when their frame is read; with two cores, drawing the pair together
halves the wall time per pair. Simulation only; the images are the same as the cameras' own.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

log = logging.getLogger(__name__)


class PairedEyeSources:
    """Frame sources for both simulated eyes that render the pair at once with a parallel renderer
    (the right eye in a worker process while this one draws the left), the other eye's image kept
    for the partner frame read at the same clock time (the scene is the same)."""

    def __init__(self, renderer: Any, clock: Any) -> None:
        self.renderer = renderer
        self.clock = clock
        self._kept: dict[str, tuple[float, np.ndarray]] = {}

    def source(self, eye: str, native: tuple[int, int]):
        import cv2

        def render(timestamp_s: float, width_px: int, height_px: int) -> np.ndarray:
            now = self.clock.now()
            kept = self._kept.pop(eye, None)
            if kept is not None and kept[0] == now:
                img = kept[1]
            else:
                pair = self.renderer.render_pair()
                img = pair[eye]
                other = "right" if eye == "left" else "left"
                self._kept[other] = (now, pair[other])
            if (width_px, height_px) != native:
                img = cv2.resize(img, (width_px, height_px), interpolation=cv2.INTER_AREA)
            return img

        return render


def use_parallel_rendering(wc: Any) -> Any | None:
    """Simulation only: render the stereo pair with the right eye in a worker process.

    The host renders each eye on its own when the camera's frame is read; with two cores, drawing
    both at once halves the wall time per pair. Returns the renderer (``close()`` it), or ``None``
    when the simulated cameras do not allow it.
    """
    host = wc.host
    stereo_cfg = wc.profile.stereo
    if host is None or stereo_cfg is None:
        return None
    from sim_devices.render import RenderError, StereoRenderer

    cams = {eye: host.emulators.get(f"cameras.{name}") for eye, name in (("left", stereo_cfg.left),
                                                                         ("right", stereo_cfg.right))}
    if any(c is None or not hasattr(c, "_source") for c in cams.values()):
        log.info("parallel rendering not available with these simulated cameras")
        return None
    opts = host.options
    try:
        renderer = StereoRenderer(host.world, noise_std=opts.noise_std, seed=int(opts.seed) * 7919 + 17,
                                  distortion=opts.distortion, parallel=True,
                                  max_canvas_px=getattr(opts, "render_canvas", "full"))
    except (RenderError, OSError) as exc:
        log.info("parallel rendering not available: %s", exc)
        return None
    paired = PairedEyeSources(renderer, wc.clock)
    for eye, cam in cams.items():
        intr = renderer.cameras[eye]
        cam._source = paired.source(eye, (int(intr.width_px), int(intr.height_px)))
    return renderer
