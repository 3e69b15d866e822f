"""Point-cloud motion predictors in plain PyTorch (RWTH section 3.2)."""

from .predictor import (
    FRAMES,
    FlowEmbedding,
    ModelConfig,
    MotionPredictor,
    build_model,
    rollout,
)

__all__ = ["FRAMES", "FlowEmbedding", "ModelConfig", "MotionPredictor", "build_model", "rollout"]
