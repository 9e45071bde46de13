"""Building blocks of 3D-MOV: ConvLSTM, frame autoencoders, fusion, the 3D voxel decoder.

Shapes use B = batch, T = time (frames), C = channels, H/W = image size, N = voxels per side.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from mov3d.errors import ParameterError


class ConvLSTMCell(nn.Module):
    """One ConvLSTM step (Shi et al. 2015, without peepholes): the four gates are one convolution of
    the concatenated input and hidden state.

    Args:
        in_channels, hidden_channels: C_in and C_h.
        kernel_size: odd; padding keeps H and W.
    """

    def __init__(self, in_channels: int, hidden_channels: int, kernel_size: int = 3):
        super().__init__()
        if kernel_size % 2 == 0:
            raise ParameterError("ConvLSTM kernel_size must be odd")
        self.hidden_channels = hidden_channels
        self.gates = nn.Conv2d(in_channels + hidden_channels, 4 * hidden_channels, kernel_size,
                               padding=kernel_size // 2)

    def forward(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """x: (B, C_in, H, W); state (h, c): (B, C_h, H, W) each. Returns the new (h, c)."""
        h, c = state
        i, f, o, g = self.gates(torch.cat([x, h], dim=1)).chunk(4, dim=1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return h, c


class ConvLSTM(nn.Module):
    """A ConvLSTM layer over a sequence. Input (B, T, C_in, H, W) -> hidden states (B, T, C_h, H, W)."""

    def __init__(self, in_channels: int, hidden_channels: int, kernel_size: int = 3):
        super().__init__()
        self.cell = ConvLSTMCell(in_channels, hidden_channels, kernel_size)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t, _, h, w = x.shape
        state = (x.new_zeros(b, self.cell.hidden_channels, h, w), x.new_zeros(b, self.cell.hidden_channels, h, w))
        outputs = []
        for step in range(t):
            state = self.cell(x[:, step], state)
            outputs.append(state[0])
        return torch.stack(outputs, dim=1)


class FrameAutoencoder(nn.Module):
    """The paper's per-modality autoencoder (Section IV-A): conv (8×8, stride 4) -> layer norm ->
    conv (4×4, stride 2) -> layer norm -> ConvLSTM; the decoder mirrors the two convolutions and
    reconstructs every input frame.

    Args:
        image_size: H = W of the input frames (84 in the paper).
        channels: (C1, C2, C_lstm).

    Input (B, T, 1, H, W) in [0, 1]; ``encode`` gives the hidden states (B, T, C_lstm, h, w) with
    h = w = 10 for 84² input; ``forward`` gives ``(hidden states, reconstruction (B, T, 1, H, W))``.
    """

    def __init__(self, image_size: int = 84, channels: tuple[int, int, int] = (32, 64, 64)):
        super().__init__()
        c1, c2, c3 = channels
        self.image_size = image_size
        s1 = (image_size + 2 * 2 - 8) // 4 + 1  # 84 -> 21
        s2 = (s1 + 2 * 1 - 4) // 2 + 1  # 21 -> 10
        self.feature_size = s2
        self.conv1 = nn.Conv2d(1, c1, 8, stride=4, padding=2)
        self.norm1 = nn.LayerNorm([c1, s1, s1])
        self.conv2 = nn.Conv2d(c1, c2, 4, stride=2, padding=1)
        self.norm2 = nn.LayerNorm([c2, s2, s2])
        self.lstm = ConvLSTM(c2, c3, 3)
        pad2 = s1 - ((s2 - 1) * 2 - 2 + 4)  # output_padding that returns to s1
        pad1 = image_size - ((s1 - 1) * 4 - 4 + 8)
        self.deconv2 = nn.ConvTranspose2d(c3, c1, 4, stride=2, padding=1, output_padding=pad2)
        self.dnorm2 = nn.LayerNorm([c1, s1, s1])
        self.deconv1 = nn.ConvTranspose2d(c1, 1, 8, stride=4, padding=2, output_padding=pad1)

    def encode(self, frames: torch.Tensor) -> torch.Tensor:
        b, t = frames.shape[:2]
        x = frames.reshape(b * t, *frames.shape[2:])  # (B*T, 1, H, W)
        x = F.relu(self.norm1(self.conv1(x)))
        x = F.relu(self.norm2(self.conv2(x)))
        return self.lstm(x.reshape(b, t, *x.shape[1:]))  # (B, T, C3, h, w)

    def decode(self, hidden: torch.Tensor) -> torch.Tensor:
        b, t = hidden.shape[:2]
        x = hidden.reshape(b * t, *hidden.shape[2:])
        x = F.relu(self.dnorm2(self.deconv2(x)))
        x = torch.sigmoid(self.deconv1(x))
        return x.reshape(b, t, *x.shape[1:])

    def forward(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        hidden = self.encode(frames)
        return hidden, self.decode(hidden)


class MFB(nn.Module):
    """Multimodal factorized bilinear pooling (Yu et al. 2017): ``z_o = Σ_k (Uᵀx)_{ok} (Vᵀy)_{ok}``,
    then power normalisation ``sign(z) sqrt(|z|)`` and L2 normalisation.

    Input x (B, D_x), y (B, D_y); output (B, out_features).
    """

    def __init__(self, in_x: int, in_y: int, out_features: int, factor: int = 5, dropout: float = 0.1):
        super().__init__()
        self.out_features, self.factor = out_features, factor
        self.proj_x = nn.Linear(in_x, out_features * factor)
        self.proj_y = nn.Linear(in_y, out_features * factor)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        joint = self.dropout(self.proj_x(x) * self.proj_y(y))
        z = joint.view(-1, self.out_features, self.factor).sum(dim=2)  # sum pooling over the factor
        z = torch.sign(z) * torch.sqrt(torch.abs(z) + 1e-12)
        return F.normalize(z, dim=1)


class Fusion(nn.Module):
    """Merge two (B, D) encodings by ``"add"``, ``"concat"`` or ``"mfb"``; output (B, out_dim)."""

    def __init__(self, mode: str, dim: int):
        super().__init__()
        if mode not in ("add", "concat", "mfb"):
            raise ParameterError(f"fusion must be add, concat or mfb, got {mode!r}")
        self.mode = mode
        self.out_dim = 2 * dim if mode == "concat" else dim
        self.mfb = MFB(dim, dim, dim) if mode == "mfb" else None

    def forward(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        if self.mode == "add":
            return a + b
        if self.mode == "concat":
            return torch.cat([a, b], dim=1)
        return self.mfb(a, b)


class VoxelDecoder(nn.Module):
    """Dense -> (C, s, s, s) -> five 3D transposed convolutions -> occupancy logits (B, N, N, N).

    Four layers double the grid (s -> 16 s, s = ceil(N / 16)); the fifth (3×3×3, stride 1) keeps or
    trims it to N: 32 -> 32 (padding 1), 32 -> 30 (the paper's grid, padding 2), 16 -> 16. Sigmoid of
    the logits is the occupancy probability.
    """

    def __init__(self, in_features: int, res: int = 32, channels: tuple[int, ...] = (256, 128, 64, 32, 16)):
        super().__init__()
        start = -(-res // 16)
        trim = 16 * start + 2 - res
        if res < 8 or trim % 2:
            raise ParameterError(f"the voxel decoder makes even grids of at least 8³ (30³ and 32³ included), "
                                 f"got {res}")
        self.res, self.start = res, start
        c = channels
        self.fc = nn.Linear(in_features, c[0] * start**3)
        layers: list[nn.Module] = []
        for i in range(4):
            layers += [nn.ConvTranspose3d(c[i], c[i + 1], 4, stride=2, padding=1), nn.BatchNorm3d(c[i + 1]), nn.ReLU()]
        layers.append(nn.ConvTranspose3d(c[4], 1, 3, stride=1, padding=trim // 2))
        self.deconv = nn.Sequential(*layers)
        self.c0 = c[0]
        self.memory_format = torch.channels_last_3d  # torch.contiguous_format: the default layout (benchmarks)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.fc(z)).view(-1, self.c0, self.start, self.start, self.start)
        # channels-last 3D: the CPU's transposed 3D convolutions run ~1.5x faster (forward and backward) in
        # that layout than in the default one (benchmarks/models.py); same weights, float rounding apart
        x = x.contiguous(memory_format=self.memory_format)
        return self.deconv(x).squeeze(1).contiguous()  # (B, N, N, N) logits
