"""Models: 3D-MOV (audio-visual LSTM autoencoder -> voxels + material) and its baselines, their
presets, and checkpoint IO. Attributes load on first use, so ``mov3d.models.presets`` (the model
names and presets) imports without torch."""

_EXPORTS = {
    "mov3d.models.layers": ("MFB", "ConvLSTM", "ConvLSTMCell", "FrameAutoencoder", "Fusion", "VoxelDecoder"),
    "mov3d.models.mov3d_net": ("R2N2", "MeanShape", "ThreeDMOV", "TLNetwork", "LossWeights", "MODELS", "build_model",
                               "model_class", "count_parameters", "estimate_flops"),
    "mov3d.models.checkpoint": ("load_checkpoint", "save_checkpoint", "export_checkpoint", "input_spec_of"),
    "mov3d.models.presets": ("MODEL_NAMES", "PRESETS", "get_preset"),
}
__all__ = [name for names in _EXPORTS.values() for name in names]


def __getattr__(name: str):
    import importlib

    for module, names in _EXPORTS.items():
        if name in names:
            return getattr(importlib.import_module(module), name)
    raise AttributeError(f"module 'mov3d.models' has no attribute {name!r}")
