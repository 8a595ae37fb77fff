"""Deep ensemble: the variance of the steering of M driving models of the same architecture, trained with
different seeds (Grewal, Tonella, Stocco, ICST 2024).

The members are trained by `monitor train` with the project's own driving-model training (`sdc.training`,
same data handling and augmentation as the driving model) on the recordings given (`training_data`), with a
small budget (`member_epochs` x `member_samples_per_epoch`), seeds seed+1 .. seed+M. They are stored in the
monitor file and cached outside the repository (`$SELFORACLE_CACHE`, default ~/.cache/selforacle/ensemble),
keyed by architecture, budget, seed and the recordings, so another monitor file needs no retraining. The score
is the sample variance (ddof 1) of the M steerings.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from selforacle.errors import DataError
from selforacle.monitors.whitebox import WhiteBoxMonitor, frame_layers, run_layers, scale, to_tensor
from selforacle.sdc.models import build_model


def cache_dir() -> Path:
    """Where trained members are cached: $SELFORACLE_CACHE/ensemble or ~/.cache/selforacle/ensemble."""
    root = os.environ.get("SELFORACLE_CACHE") or Path.home() / ".cache" / "selforacle"
    return Path(root) / "ensemble"


def _recording_key(folder: str) -> list[Any]:
    log = Path(folder) / "driving_log.csv"
    stat = log.stat() if log.is_file() else None
    return [str(Path(folder).resolve()), stat.st_size if stat else 0, int(stat.st_mtime) if stat else 0]


class Ensemble(WhiteBoxMonitor):
    """Variance of the steering of `members` independently seeded copies of the driving model's architecture."""

    kind = "ensemble"

    def __init__(self, *, members: int = 5, training_data: tuple[str, ...] | list[str] = (),
                 member_epochs: int = 3, member_samples_per_epoch: int = 3000, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.members = members
        self.training_data = tuple(str(d) for d in training_data)
        self.member_epochs = member_epochs
        self.member_samples_per_epoch = member_samples_per_epoch

    def _check_params(self) -> None:
        super()._check_params()
        if int(self.members) < 2:
            raise DataError(f"an ensemble needs at least 2 members, got {self.members}")
        if not self.training_data:
            raise DataError("the ensemble trains its members on recordings with steering: give training_data "
                            "(`monitor train --data`)")

    def member_key(self, seed: int) -> str:
        d = self.driver
        spec = {"arch": d.name, "params": d.params, "seed": seed, "epochs": int(self.member_epochs),
                "samples": int(self.member_samples_per_epoch),
                "data": [_recording_key(f) for f in self.training_data]}
        return hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()[:20]

    def _fit(self, frames: np.ndarray, groups: np.ndarray, progress: bool) -> dict[str, Any]:
        from selforacle.sdc.training import TrainingConfig, load_driving_data, train_model
        from selforacle.sdc.weights import load_model, save_model

        d = self.driver
        data = None
        self.members_: list[nn.Module] = []
        cached = 0
        for i in range(int(self.members)):
            seed = int(self.seed) + 1 + i
            path = cache_dir() / f"{d.name}-{self.member_key(seed)}.pt"
            if path.is_file():
                model, _, _ = load_model(path)
                cached += 1
            else:
                if data is None:
                    data = load_driving_data(self.training_data, d.preprocessing)
                cfg = TrainingConfig(epochs=int(self.member_epochs), samples_per_epoch=int(self.member_samples_per_epoch),
                                     seed=seed, progress=progress)
                model, summary = train_model(d.name, data, cfg, **d.params)
                save_model(path, d.name, model, preprocessing=d.preprocessing, training=summary)
            self.members_.append(model.eval())
        return {**super()._fit(frames, groups, progress), "members": int(self.members), "members_from_cache": cached}

    @torch.inference_mode()
    def _score_items(self, frames: np.ndarray, idx: np.ndarray) -> np.ndarray:
        needed, window = self.windows(idx)
        x = scale(to_tensor(frames[needed]))
        steer = []
        for member in self.members_:
            out = run_layers(frame_layers(member), x)
            steer.append(self.steering_from(member, out.squeeze(-1) if out.shape[-1] == 1 else out, window))
        return torch.stack(steer).double().var(dim=0, unbiased=True).numpy()

    def _state_dict(self) -> dict[str, Any]:
        return {**super()._state_dict(),
                "members": [{k: v.detach().clone() for k, v in m.state_dict().items()} for m in self.members_]}

    def _load_state_dict(self, state: dict[str, Any]) -> None:
        super()._load_state_dict(state)
        self.members_ = []
        for weights in state["members"]:
            member = build_model(self.driver_.name, **self.driver_.params)
            member.load_state_dict(weights)
            self.members_.append(member.eval())
