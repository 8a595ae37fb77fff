"""VGG19 up to block4_conv1, with torchvision's parameter names, and DeepRoad's content and style features.

torchvision does not import beside the CPU torch used here, so the network is defined in the project. Its
`features` module keeps torchvision's layer indices (features.0 = block1_conv1 ... features.19 = block4_conv1),
so `features.N.weight` / `features.N.bias` of a torchvision VGG19 ImageNet state dict load unchanged; layers
after block4_conv1 (features.21 ... features.34, classifier.*) are ignored, never run.

Features (DeepRoad): content = ReLU(block3_conv2) activations (features.12 + ReLU), style = the Gram matrix of
ReLU(block4_conv1) (features.19 + ReLU), divided by the number of spatial positions so that 224x224 and 120x90
inputs give values of the same scale. Input: RGB in [0, 1] with ImageNet normalisation.
"""

from __future__ import annotations

import os

import numpy as np
import torch
from torch import nn

from selforacle.errors import DataError

#: (index in torchvision's vgg19().features, in channels, out channels) of the convolutions that are run.
CONVS: tuple[tuple[int, int, int], ...] = (
    (0, 3, 64), (2, 64, 64),
    (5, 64, 128), (7, 128, 128),
    (10, 128, 256), (12, 256, 256), (14, 256, 256), (16, 256, 256),
    (19, 256, 512),
)
POOLS = (4, 9, 18)
CONTENT_LAYER = 13  # ReLU after block3_conv2 (features.12)
STYLE_LAYER = 20  # ReLU after block4_conv1 (features.19)
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def vgg19_features() -> nn.Sequential:
    """torchvision's vgg19().features[:21] (block1_conv1 ... block4_conv1 + ReLU), same indices and names."""
    convs = {i: (cin, cout) for i, cin, cout in CONVS}
    layers: list[nn.Module] = []
    for i in range(STYLE_LAYER + 1):
        if i in convs:
            layers.append(nn.Conv2d(*convs[i], kernel_size=3, padding=1))
        elif i in POOLS:
            layers.append(nn.MaxPool2d(kernel_size=2, stride=2))
        else:
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def expected_shapes() -> dict[str, tuple[int, ...]]:
    """Parameter name -> shape for the layers that are run (torchvision naming)."""
    shapes: dict[str, tuple[int, ...]] = {}
    for i, cin, cout in CONVS:
        shapes[f"features.{i}.weight"] = (cout, cin, 3, 3)
        shapes[f"features.{i}.bias"] = (cout,)
    return shapes


def content_dim(height: int, width: int) -> int:
    """Number of content values (block3_conv2 activations) for an input of height x width."""
    return 256 * (height // 2 // 2) * (width // 2 // 2)


def feature_dim(height: int, width: int) -> int:
    """Length of one frame's DeepRoad feature vector: content + 512x512 Gram."""
    return content_dim(height, width) + 512 * 512


class VGG19Features(nn.Module):
    """VGG19 to block4_conv1 that maps uint8 frames to DeepRoad's concatenated content + style vectors."""

    def __init__(self) -> None:
        super().__init__()
        self.features = vgg19_features()
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def init_random(self, seed: int) -> VGG19Features:
        """Seeded random initialisation as torchvision's (Kaiming normal, fan_out, zero bias): the stand-in."""
        gen = torch.Generator().manual_seed(seed)
        with torch.no_grad():
            for m in self.features:
                if isinstance(m, nn.Conv2d):
                    std = (2.0 / (m.out_channels * 9)) ** 0.5
                    m.weight.copy_(torch.randn(m.weight.shape, generator=gen) * std)
                    m.bias.zero_()
        return self

    @torch.inference_mode()
    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 (N, H, W, 3) RGB -> float32 (N, feature_dim) = [content | Gram / positions]."""
        x = frames.permute(0, 3, 1, 2).float().div_(255.0)
        x = (x - self.mean) / self.std
        content = None
        for i, layer in enumerate(self.features):
            x = layer(x)
            if i == CONTENT_LAYER:
                content = x.flatten(1)
        style = x.flatten(2)  # (N, 512, positions)
        gram = torch.bmm(style, style.transpose(1, 2)).div_(style.shape[2])
        return torch.cat([content, gram.flatten(1)], dim=1)


def load_vgg19_weights(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """The run layers' tensors from a torchvision VGG19 state dict file (loaded with weights_only=True)."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise DataError(f"VGG19 weights file not found: {path}")
    try:  # mmap: a full 548 MB torchvision file is not read into memory, only the layers used
        state = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    except Exception:
        try:  # files in the legacy (non-zip) format cannot be memory-mapped
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:
            raise DataError(f"{path} is not a loadable state dict: {exc}".splitlines()[0]) from exc
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise DataError(f"{path} does not hold a state dict (got {type(state).__name__})")
    out: dict[str, torch.Tensor] = {}
    missing, wrong = [], []
    for name, shape in expected_shapes().items():
        tensor = state.get(name)
        if tensor is None:
            tensor = state.get(f"module.{name}")  # saved from DataParallel
        if not isinstance(tensor, torch.Tensor):
            missing.append(name)
        elif tuple(tensor.shape) != shape:
            wrong.append(f"{name} {tuple(tensor.shape)} (expected {shape})")
        else:
            out[name.removeprefix("features.")] = tensor.detach().to(torch.float32).clone()
    if missing or wrong:
        problems = (["missing " + ", ".join(missing)] if missing else []) + (["wrong shape " + "; ".join(wrong)]
                                                                           if wrong else [])
        raise DataError(f"{path} is not a torchvision VGG19 state dict: {'; '.join(problems)}")
    return out


def weights_fingerprint(weights: dict[str, torch.Tensor]) -> str:
    """Short checksum of the loaded weights, so outputs can say which weights produced them."""
    import hashlib

    h = hashlib.sha256()
    for name in sorted(weights):
        h.update(name.encode())
        h.update(np.ascontiguousarray(weights[name].numpy()).tobytes())
    return h.hexdigest()[:16]
