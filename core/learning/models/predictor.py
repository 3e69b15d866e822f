"""The motion predictor: per-frame features, FlowNet3D-style flow embedding over a pairwise tree of
the last 4 frames, a refinement head giving an M × 3 motion [m] for every point of the last frame,
and autoregressive rollout for longer horizons (RWTH section 3.2, Deng & Zakhor's structure).

The head's last layer is zero-initialised, so an untrained model predicts zero motion: it starts
exactly at the identity baseline, which the paper's models never beat (their Table 2).
With ``mould=True`` (the paper's "M" variants) the mould's CAD cloud is a fifth, static input,
embedded against the last frame like another frame.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from .common import gather, knn, mlp
from .extractors import EXTRACTORS

FRAMES = 4


class FlowEmbedding(nn.Module):
    """FlowNet3D flow embedding: for each point i of the later frame, its k neighbours j in the earlier
    frame — looked up in feature space (Deng & Zakhor, k = 24) — give act(W₁f_i + W₂g_j + W₃(x_j − x_i));
    max over j, then an MLP. The first layer is linear, so each point is projected once."""

    def __init__(self, c_a: int, c_b: int, out: int, k: int = 24) -> None:
        super().__init__()
        self.k = k
        self.w_b = nn.Linear(c_b, out)
        self.w_a = nn.Linear(c_a, out, bias=False)
        self.w_x = nn.Linear(3, out, bias=False)
        self.act = nn.LeakyReLU(0.2)
        self.post = mlp([out, out])

    def forward(self, xyz_a: torch.Tensor, f_a: torch.Tensor, xyz_b: torch.Tensor, f_b: torch.Tensor) -> torch.Tensor:
        """Earlier frame a, later frame b → B × N_b × out at b's points."""
        idx = knn(f_b, f_a, self.k) if f_a.shape[-1] == f_b.shape[-1] else knn(xyz_b, xyz_a, self.k)
        pa = self.w_a(f_a) + self.w_x(xyz_a)
        return self.post(self.act(self.w_b(f_b) - self.w_x(xyz_b) + gather(pa, idx).amax(dim=2)))


@dataclass
class ModelConfig:
    extractor: str = "edgeconv"  # edgeconv | pointnet2 | convpoint
    mould: bool = False  # the "M" variant: the mould's CAD cloud as an extra input
    width: int = 64
    k: int = 16
    k_flow: int = 24
    motion_scale_m: float = 0.01  # the head's output unit: 1 cm, so its outputs are order one
    # flow: the flow-embedding predictor below; rigid-flow: the rigid baseline corrected by an SE(3)
    # head for the tool and a residual flow for the rest (``rigid_flow``; static-graph EdgeConv)
    arch: str = "flow"

    @property
    def name(self) -> str:
        if self.arch == "rigid-flow":
            return "rigid-flow" + ("-M" if self.mould else "")
        return self.extractor + ("-M" if self.mould else "")


class MotionPredictor(nn.Module):
    """4 frames B × 4 × N × 6 (XYZ [m] + RGB) (+ mould B × K × 6) → motion B × N × 3 [m] of frame 3's points."""

    def __init__(self, cfg: ModelConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg = cfg or ModelConfig()
        w = cfg.width
        self.extract = EXTRACTORS[cfg.extractor](3, out=w, k=cfg.k)
        self.flow01 = FlowEmbedding(w, w, w, cfg.k_flow)
        self.flow23 = FlowEmbedding(w, w, w, cfg.k_flow)
        self.flow_top = FlowEmbedding(w, w, w, cfg.k_flow)
        self.flow_mould = FlowEmbedding(w, w, w, cfg.k_flow) if cfg.mould else None
        head_in = 3 * w + (w if cfg.mould else 0) + 3
        self.head = mlp([head_in, 128, 64], last_act=True)
        self.last = nn.Linear(64, 3)
        nn.init.zeros_(self.last.weight)
        nn.init.zeros_(self.last.bias)

    def frame_features(self, frames: torch.Tensor) -> torch.Tensor:
        """Per-point features B × T × N × width of each of T frames (B × T × N × 6), one shared
        extractor for all of them; each frame's features depend on that frame alone."""
        b, t, n, c = frames.shape
        feats = self.extract(frames[..., :3].reshape(b * t, n, 3), frames[..., 3:].reshape(b * t, n, c - 3))
        return feats.reshape(b, t, n, -1)

    def mould_features(self, mould: torch.Tensor | None) -> torch.Tensor | None:
        """The mould cloud's features (the "M" variants), or None for the others."""
        if self.flow_mould is None:
            return None
        if mould is None:
            raise ValueError(f"{self.cfg.name} needs the mould's CAD cloud")
        return self.extract(mould[..., :3], mould[..., 3:])

    def motion(
        self, xyz: list[torch.Tensor], f: list[torch.Tensor], mould: torch.Tensor | None = None, f_mould: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Motion B × N × 3 [m] of the last frame's points from the 4 frames' xyz and features."""
        e01 = self.flow01(xyz[0], f[0], xyz[1], f[1])
        e23 = self.flow23(xyz[2], f[2], xyz[3], f[3])
        top = self.flow_top(xyz[1], e01, xyz[3], e23)
        parts = [f[3], e23, top, xyz[3]]
        if self.flow_mould is not None:
            if mould is None or f_mould is None:
                raise ValueError(f"{self.cfg.name} needs the mould's CAD cloud")
            parts.insert(3, self.flow_mould(mould[..., :3], f_mould, xyz[3], f[3]))
        return self.cfg.motion_scale_m * self.last(self.head(torch.cat(parts, -1)))

    def forward(self, frames: torch.Tensor, mould: torch.Tensor | None = None) -> torch.Tensor:
        if frames.shape[1] != FRAMES:
            raise ValueError(f"the predictor takes {FRAMES} frames, got {frames.shape[1]}")
        xyz = [frames[:, t, :, :3] for t in range(FRAMES)]
        f = list(self.frame_features(frames).unbind(1))
        return self.motion(xyz, f, mould, self.mould_features(mould))


def rollout(model: nn.Module, frames: torch.Tensor, horizon: int, mould: torch.Tensor | None = None) -> list[torch.Tensor]:
    """Autoregressive prediction: move the last frame's points by the predicted motion, append the
    result as the newest frame, repeat. Returns ``horizon`` clouds B × N × 6; point i of each is the
    same physical point as point i of the last input frame (for end-point errors).

    For a ``MotionPredictor`` each frame's features are computed once and reused while the frame
    stays in the window (and the mould's once): the same result as calling the model on every
    window, at about a third of the cost over 3 steps and less beyond (training unrolls, evaluation
    rolls out 10)."""
    if hasattr(model, "rollout"):  # a model that predicts the whole horizon at once (rigid-flow)
        return model.rollout(frames, horizon, mould)
    if not isinstance(model, MotionPredictor):
        window, out = frames, []
        for _ in range(horizon):
            nxt = window[:, -1].clone()
            nxt[..., :3] = nxt[..., :3] + model(window, mould)
            out.append(nxt)
            window = torch.cat([window[:, 1:], nxt.unsqueeze(1)], 1)
        return out
    if frames.shape[1] != FRAMES:
        raise ValueError(f"the predictor takes {FRAMES} frames, got {frames.shape[1]}")
    xyz = [frames[:, t, :, :3] for t in range(FRAMES)]
    feats = list(model.frame_features(frames).unbind(1))
    f_mould = model.mould_features(mould)
    out = []
    for step in range(horizon):
        nxt = torch.cat([xyz[-1] + model.motion(xyz, feats, mould, f_mould), frames[:, -1, :, 3:]], -1)
        out.append(nxt)
        if step + 1 < horizon:
            xyz = xyz[1:] + [nxt[..., :3]]
            feats = feats[1:] + [model.frame_features(nxt.unsqueeze(1))[:, 0]]
    return out


ARCHS = ("flow", "rigid-flow")


def build_model(cfg: ModelConfig, seed: int = 0) -> nn.Module:
    """The model of ``cfg.arch``, its weights drawn from ``seed``."""
    if cfg.arch not in ARCHS:
        raise ValueError(f"arch must be one of {ARCHS}, got {cfg.arch!r}")
    torch.manual_seed(seed)
    if cfg.arch == "rigid-flow":
        from .rigid_flow import RigidFlowPredictor

        return RigidFlowPredictor(cfg)
    return MotionPredictor(cfg)


def config_dict(cfg: ModelConfig) -> dict:
    return asdict(cfg)
