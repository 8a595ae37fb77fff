"""A closed-loop run's frames taken from its open-loop recording for as long as the two runs are one.

Until the healing policy first acts, a closed-loop run drives exactly as the open-loop run of the same setting
(the same simulator seed, agent and speed limit; the renderer is a function of the pose, the condition and the
frame number): its frames are the open-loop run's, bit for bit, as the camera delivers the decoded JPEG that the
recording keeps. `RecordedFrames` serves them from the recording instead of rendering and encoding them again.
It checks each frame's logged speed, cross-track error and time against the simulator's and stops serving at the
first difference (a recording of another setting), and the runner stops asking once the policy has acted.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from selforacle.data.recordings import FLOAT_FORMAT, read_log
from selforacle.jpeg import CameraFrame

#: Logged telemetry each served frame must match, as the recorder formats it.
CHECKED = ("speed", "cte", "time_s")


def _logged(name: str, value: Any) -> str:
    value = round(float(value), 4) if name == "time_s" else float(value)
    return f"{value:{FLOAT_FORMAT}}"


class RecordedFrames:
    """The centre frames of the open-loop recording at `root`, row by row, while they are this run's."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)
        log = read_log(self.root)
        self.images = [Path(p) if isinstance(p, str | os.PathLike) else None for p in log["center_path"]] \
            if "center_path" in log else []
        self.telemetry = [[_logged(c, v) for c, v in zip(CHECKED, row, strict=True)]
                          for row in zip(*(log[c] for c in CHECKED), strict=True)] \
            if all(c in log for c in CHECKED) else []
        self.served = 0
        self.stopped = not self.images or len(self.telemetry) != len(self.images)

    def frames(self, row: int, telemetry: dict[str, Any]) -> dict[str, CameraFrame] | None:
        """Row `row`'s frames (centre only) when the recording holds it and its telemetry is `telemetry`'s;
        None (and None from then on) otherwise."""
        if self.stopped or row >= len(self.images) or self.telemetry[row] != [_logged(c, telemetry[c])
                                                                              for c in CHECKED]:
            self.stopped = True
            return None
        path = self.images[row]
        if path is None or not path.is_file():
            self.stopped = True
            return None
        self.served += 1
        return {"center": CameraFrame.from_jpeg(path.read_bytes())}

    def stop(self) -> None:
        """Serve no more frames: the run has acted differently from the recording's."""
        self.stopped = True
