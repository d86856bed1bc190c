"""Rendering a rollout as a replay: how many physics steps per frame, and the frames as a GIF.

Shared by the API's replay endpoint and `catgait replay`, so both play a trial at real time with
the same frame budget.
"""

from __future__ import annotations

import io
import math

import numpy as np

MAX_REPLAY_FRAMES = 150  # longer trials are rendered with fewer frames per simulated second
BASE_RENDER_EVERY = 40  # physics steps per frame at 1 kHz: 25 frames per simulated second


def replay_render_every(seconds: float, dt: float) -> int:
    """Physics steps per replay frame: 25 fps of simulated time, fewer for long trials (cap on frames).

    Kept a multiple of 10 ms so the GIF (whose delays are in centiseconds) plays at real time.
    """
    steps = int(math.ceil(seconds / dt))
    every = max(BASE_RENDER_EVERY, int(math.ceil(steps / MAX_REPLAY_FRAMES)))
    per_cs = max(1, int(round(0.01 / dt)))
    return int(math.ceil(every / per_cs) * per_cs)


def frames_to_gif(frames: list[np.ndarray], frame_ms: float) -> bytes:
    """Encode RGB frames as a looping animated GIF (one adaptive palette per frame)."""
    from PIL import Image

    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)).quantize(colors=128, dither=Image.Dither.NONE)
              for f in frames]
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=int(round(frame_ms)),
                   loop=0, disposal=1)
    return buf.getvalue()
