import pytest
import torch
from torch.nn import functional as F

from mov3d.errors import ParameterError
from mov3d.models import (
    MFB,
    R2N2,
    ConvLSTM,
    MeanShape,
    ThreeDMOV,
    TLNetwork,
    build_model,
    count_parameters,
    estimate_flops,
)

torch.set_num_threads(1)


@pytest.fixture
def gen():
    return torch.Generator().manual_seed(7)


def _inputs(gen, b=2, t=3):
    return torch.rand(b, t, 1, 84, 84, generator=gen), torch.rand(b, t, 1, 84, 84, generator=gen)


@pytest.mark.parametrize("t", [1, 10])
@pytest.mark.parametrize("res", [30, 32])
def test_shapes_through_every_model(gen, t, res):
    frames, audio = _inputs(gen, 2, t)
    for variant in ("av", "a", "v"):
        out = ThreeDMOV(variant, "add", res, n_materials=5, channels=(8, 16, 16), embed_dim=32)(frames, audio)
        assert out["occupancy_logits"].shape == (2, res, res, res)
        assert (out["material_logits"] is None) == (variant == "v")
        if variant != "a":
            assert out["frames_recon"].shape == (2, t, 1, 84, 84)
    for fusion in ("concat", "mfb"):
        out = ThreeDMOV("av", fusion, res, channels=(8, 16, 16), embed_dim=32)(frames, audio)
        assert out["occupancy_logits"].shape == (2, res, res, res)
    assert TLNetwork(res)(frames, audio)["occupancy_logits"].shape == (2, res, res, res)
    assert R2N2(res, channels=16, feature_dim=64)(frames)["occupancy_logits"].shape == (2, res, res, res)
    assert MeanShape(res)(frames)["occupancy_logits"].shape == (2, res, res, res)


def test_convlstm_matches_a_step_by_step_reference(gen):
    layer = ConvLSTM(3, 4, 3)
    x = torch.randn(2, 5, 3, 6, 7, generator=gen)
    got = layer(x)
    w, b = layer.cell.gates.weight, layer.cell.gates.bias
    h = torch.zeros(2, 4, 6, 7)
    c = torch.zeros(2, 4, 6, 7)
    for t in range(5):  # the textbook equations, gate by gate
        z = F.conv2d(torch.cat([x[:, t], h], 1), w, b, padding=1)
        i, f, o, g = z[:, 0:4], z[:, 4:8], z[:, 8:12], z[:, 12:16]
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        assert torch.allclose(got[:, t], h, atol=1e-6), f"step {t}"


def test_mfb_matches_the_direct_bilinear_form(gen):
    mfb = MFB(3, 4, out_features=2, factor=3).eval()
    x = torch.randn(5, 3, generator=gen)
    y = torch.randn(5, 4, generator=gen)
    ux, bx = mfb.proj_x.weight.view(2, 3, 3), mfb.proj_x.bias.view(2, 3)  # (o, k, in)
    vy, by = mfb.proj_y.weight.view(2, 3, 4), mfb.proj_y.bias.view(2, 3)
    z = torch.zeros(5, 2)
    for o in range(2):  # z_o = Σ_k (u_ok·x + b) (v_ok·y + b): a rank-k bilinear form
        for k in range(3):
            z[:, o] += (x @ ux[o, k] + bx[o, k]) * (y @ vy[o, k] + by[o, k])
    z = torch.sign(z) * torch.sqrt(z.abs() + 1e-12)
    assert torch.allclose(mfb(x, y), F.normalize(z, dim=1), atol=1e-6)


def test_gradients_reach_every_parameter(gen):
    model = ThreeDMOV("av", "mfb", 32, n_materials=4, channels=(8, 16, 16), embed_dim=32)
    frames, audio = _inputs(gen, 2, 2)
    out = model(frames, audio)
    target = (torch.rand(2, 32, 32, 32, generator=gen) > 0.7).float()
    loss = (F.binary_cross_entropy_with_logits(out["occupancy_logits"], target)
            + F.mse_loss(out["frames_recon"], frames) + F.mse_loss(out["audio_recon"], audio)
            + F.cross_entropy(out["material_logits"], torch.tensor([1, 3])))
    loss.backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not torch.any(p.grad != 0)]
    assert not missing, missing


def test_mean_shape_fits_the_training_mean():
    targets = torch.zeros(4, 30, 30, 30)
    targets[:2, 10:20] = 1
    model = MeanShape(30).fit(targets)
    prob = torch.sigmoid(model(torch.zeros(3, 1, 1, 84, 84))["occupancy_logits"])
    assert prob.shape == (3, 30, 30, 30)
    assert torch.allclose(prob[0, 15, 0, 0], torch.tensor(0.5), atol=1e-4)
    assert prob[0, 0, 0, 0] < 1e-3


def test_flop_estimate_by_hand():
    lin = torch.nn.Linear(10, 7)
    assert estimate_flops(lin, torch.zeros(3, 10)) == 2 * 3 * 10 * 7
    conv = torch.nn.Conv2d(2, 5, 3, padding=1)
    assert estimate_flops(conv, torch.zeros(1, 2, 8, 8)) == 2 * 5 * 8 * 8 * 2 * 9
    assert count_parameters(lin) == 77


def test_bad_names():
    with pytest.raises(ParameterError):
        ThreeDMOV("va")
    with pytest.raises(ParameterError):
        ThreeDMOV("av", "multiply")
    with pytest.raises(ParameterError):
        build_model("resnet")
    with pytest.raises(ParameterError):
        ThreeDMOV("av", "add", res=31)
    assert ThreeDMOV("a", "add", res=16, channels=(4, 8, 8), embed_dim=8)(
        None, torch.zeros(1, 1, 1, 84, 84))["occupancy_logits"].shape == (1, 16, 16, 16)


def test_modality_dropout_only_acts_in_training(gen):
    frames, audio = _inputs(gen, 4, 2)
    plain = ThreeDMOV("av", "add", 32, channels=(8, 16, 16), embed_dim=16).eval()
    dropping = ThreeDMOV("av", "add", 32, channels=(8, 16, 16), embed_dim=16, modality_dropout=0.9)
    dropping.load_state_dict(plain.state_dict())
    dropping.eval()
    assert torch.equal(plain(frames, audio)["occupancy_logits"], dropping(frames, audio)["occupancy_logits"])
    dropping.train()
    assert dropping(frames, audio)["occupancy_logits"].shape == (4, 32, 32, 32)
    with pytest.raises(ParameterError):
        ThreeDMOV("av", modality_dropout=1.0)


def test_audio_gate_starts_as_the_visual_model():
    import torch

    from mov3d.models.mov3d_net import ThreeDMOV

    torch.manual_seed(0)
    model = ThreeDMOV("av", "add", res=16, channels=(4, 8, 8), embed_dim=16, audio_gate=True).eval()
    frames = torch.rand(2, 2, 1, 84, 84)
    a = model(frames, torch.rand(2, 2, 1, 84, 84))["occupancy_logits"]
    b = model(frames, torch.rand(2, 2, 1, 84, 84))["occupancy_logits"]
    assert torch.equal(a, b)  # the audio cannot change the shape until the gate opens
    out = model(frames, torch.rand(2, 2, 1, 84, 84))
    out["occupancy_logits"].sum().backward()
    assert model.audio_gate.grad is not None and model.audio_gate.grad.abs().sum() > 0


@pytest.mark.parametrize("res", [30, 32])
def test_voxel_decoder_layout_changes_speed_not_values(gen, res):
    """The decoder runs channels-last 3D for speed: its logits and gradients equal the default layout's
    (float32 summation order apart) in training and in evaluation mode."""
    from mov3d.models.layers import VoxelDecoder

    decoder = VoxelDecoder(16, res, channels=(32, 16, 8, 8, 4))
    z = torch.randn(3, 16, generator=gen)
    for train in (True, False):
        decoder.train(train)
        state = {k: v.clone() for k, v in decoder.state_dict().items()}
        results = []
        for layout in (torch.contiguous_format, torch.channels_last_3d):
            decoder.memory_format = layout
            decoder.zero_grad()
            decoder.load_state_dict(state)  # batch norm's running statistics: the same before each pass
            out = decoder(z)
            assert out.shape == (3, res, res, res) and out.is_contiguous()
            (out * torch.linspace(-1, 1, out.numel()).view_as(out)).sum().backward()
            results.append((out.detach(), decoder.fc.weight.grad.clone()))
        (a, ga), (b, gb) = results
        # float32 rounding, relative to each tensor's scale (batch norm over 3 items amplifies it)
        assert (a - b).abs().max() <= 1e-4 * a.abs().max()
        assert (ga - gb).abs().max() <= 1e-4 * ga.abs().max()


def _library_model(gen, n_shapes=5, res=8):
    torch.manual_seed(1)
    model = ThreeDMOV("av", "add", res=res, channels=(4, 8, 8), embed_dim=16, n_shapes=n_shapes).eval()
    shapes = torch.rand(n_shapes, res, res, res, generator=gen) < 0.4
    return model.set_library(shapes), shapes


def test_shape_library_index_is_exact(gen):
    model, shapes = _library_model(gen)
    assert model.library_index(shapes.float()).tolist() == [0, 1, 2, 3, 4]
    other = shapes[[3, 1]].clone()
    other[0, 0, 0, 0] = ~other[0, 0, 0, 0]  # one voxel off: no longer a library shape
    assert model.library_index(other.float()).tolist() == [-1, 1]
    # a strict subset or superset of an entry is not that entry
    inner = shapes[2] & (torch.rand(shapes[2].shape, generator=gen) < 0.5)
    assert model.library_index(torch.stack([inner, shapes[2] | ~shapes[2]]).float()).tolist() == [-1, -1]


def test_shape_library_output_is_the_documented_blend(gen):
    model, shapes = _library_model(gen)
    frames, audio = _inputs(gen)
    with torch.no_grad():
        model.library_gate.fill_(0.7)
        out = model(frames, audio)
    weights = torch.softmax(out["shape_logits"], 1)
    gate = torch.sigmoid(torch.tensor(0.7))
    by_hand = gate * torch.einsum("bk,kxyz->bxyz", weights, shapes.float()) + (1 - gate) * torch.sigmoid(
        out["decoder_logits"])
    assert torch.allclose(torch.sigmoid(out["occupancy_logits"]), by_hand, atol=1e-5)
    # a certain head and an open gate give back the library shape itself
    with torch.no_grad():
        model.shape_head.weight.zero_()
        model.shape_head.bias.copy_(torch.tensor([0.0, 0.0, 40.0, 0.0, 0.0]))
        model.library_gate.fill_(30.0)
        out = model(frames, audio)
    assert torch.equal(torch.sigmoid(out["occupancy_logits"]) > 0.5, shapes[2].expand(2, -1, -1, -1))


def test_shape_library_bad_input(gen):
    model, shapes = _library_model(gen)
    with pytest.raises(ParameterError, match="shape library"):
        model.set_library(shapes[:3])
    with pytest.raises(ParameterError, match="shape library"):
        ThreeDMOV("v", res=8, channels=(4, 8, 8), embed_dim=16).set_library(shapes)
    with pytest.raises(ParameterError, match="n_shapes"):
        ThreeDMOV("v", res=8, channels=(4, 8, 8), embed_dim=16, n_shapes=-1)
