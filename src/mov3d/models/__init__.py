"""Models: 3D-MOV (audio-visual LSTM autoencoder -> voxels + material) and its baselines."""

from mov3d.models.layers import MFB, ConvLSTM, ConvLSTMCell, FrameAutoencoder, Fusion, VoxelDecoder
from mov3d.models.mov3d_net import (
    R2N2,
    MeanShape,
    ThreeDMOV,
    TLNetwork,
    build_model,
    count_parameters,
    estimate_flops,
)

__all__ = ["MFB", "ConvLSTM", "ConvLSTMCell", "FrameAutoencoder", "Fusion", "VoxelDecoder", "R2N2", "MeanShape",
           "ThreeDMOV", "TLNetwork", "build_model", "count_parameters", "estimate_flops"]
