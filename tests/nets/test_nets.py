import pytest
import torch

from walkaid.nets import (
    FEATURE_SETS,
    Dis,
    GanConfig,
    Gen,
    GONetConfig,
    GONetTConfig,
    InvGen,
    TemporalHead,
    build_gonet,
    build_gonet_t,
    init_dcgan_weights,
    merge_temporal_heads,
    residual_energies,
)
from walkaid.nets.info import count_model

PAPER = GanConfig(image_size=128, channels=3, width=64, latent=100)
SMALL = GanConfig(image_size=32, channels=3, width=8, latent=16)


@pytest.mark.parametrize("cfg", [PAPER, SMALL, GanConfig(64, 6, 16, 100), GanConfig(32, 4, 8, 10)])
def test_gan_shapes(cfg):
    batch = 2
    z = torch.randn(batch, cfg.latent)
    image = Gen(cfg).eval()(z)
    assert image.shape == (batch, cfg.channels, cfg.image_size, cfg.image_size)
    assert image.abs().max() <= 1.0  # tanh output, the [-1, 1] image range
    assert InvGen(cfg).eval()(image).shape == (batch, cfg.latent)
    dis = Dis(cfg).eval()
    assert dis.features(image).shape == (batch, *cfg.feature_shape)
    assert dis(image).shape == (batch,)


def test_paper_feature_map_is_512x8x8():
    assert PAPER.feature_shape == (512, 8, 8)


@pytest.mark.parametrize("bad", [dict(image_size=30), dict(image_size=16), dict(width=0), dict(latent=0)])
def test_gan_config_rejects_bad_sizes(bad):
    with pytest.raises(ValueError):
        GanConfig(**bad)


@pytest.mark.parametrize("features", FEATURE_SETS)
def test_gonet_every_ablation_gives_a_probability_and_gradients(features):
    model = build_gonet(GONetConfig(image_size=32, channels=3, width=8, features=features, latent=16))
    model.apply(init_dcgan_weights)
    x = torch.rand(4, 3, 32, 32) * 2 - 1
    p = model(x)
    assert p.shape == (4,)
    assert torch.all((p > 0) & (p < 1)) and not torch.isnan(p).any()
    p.sum().backward()
    keys = set(features.split("+"))
    # Which parts of the feature extractor each feature depends on (Dis.to_logit: never used).
    needed = {"extractor.invgen", "extractor.gen"} if keys & {"R", "D"} else set()
    if keys & {"D", "F"}:
        needed.add("extractor.dis.down")
    for name, param in model.named_parameters():
        part = ".".join(name.split(".")[:2]) if not name.startswith("extractor.dis") else ".".join(name.split(".")[:3])
        if name.startswith("head.") or part in needed:
            assert param.grad is not None, name
            assert torch.isfinite(param.grad).all(), name
        else:
            assert param.grad is None, name


def test_gan_parameters_all_receive_gradients():
    cfg = SMALL
    gen, invgen, dis = Gen(cfg), InvGen(cfg), Dis(cfg)
    loss = dis(gen(invgen(torch.randn(3, 3, 32, 32)))).sum()
    loss.backward()
    for module in (gen, invgen, dis):
        for name, param in module.named_parameters():
            assert param.grad is not None and param.grad.abs().sum() > 0, name


def test_unknown_feature_set_is_rejected():
    for bad in ("R+X", "", "R+R", "DRF"):
        with pytest.raises(ValueError):
            GONetConfig(features=bad).feature_keys


@pytest.mark.parametrize("cfg", [GONetTConfig(image_size=32, width=8, latent=16), GONetTConfig(image_size=32, channels=6, width=8, features="D+F", latent=16)])
def test_step_over_a_sequence_equals_the_sequence_forward(cfg):
    model = build_gonet_t(cfg).eval()
    frames = torch.rand(2, 7, cfg.channels, 32, 32) * 2 - 1
    with torch.no_grad():
        whole = model(frames)  # (B, T)
        state = model.initial_state(batch=2)
        stepped = []
        for t in range(frames.shape[1]):
            p, state = model.step(frames[:, t], state)
            stepped.append(p)
    assert whole.shape == (2, 7)
    assert torch.allclose(torch.stack(stepped, dim=1), whole, atol=1e-6)


@pytest.mark.parametrize("features", ["R+D+F", "D"])
def test_merged_heads_give_the_mean_of_the_members_logits_stepped_as_live(features):
    torch.manual_seed(0)
    cfg = GONetTConfig(image_size=32, width=8, latent=16, features=features, reduced=3, hidden=4)
    members = [TemporalHead(cfg).eval() for _ in range(3)]
    merged = merge_temporal_heads(members).eval()
    assert (merged.cfg.reduced, merged.cfg.hidden) == (9, 12)
    extractor = build_gonet_t(cfg).extractor.eval()
    frames = torch.rand(5, 3, 32, 32) * 2 - 1
    with torch.no_grad():
        features_per_frame = [extractor(frames[t : t + 1]) for t in range(5)]
        logit = lambda p: torch.log(p) - torch.log1p(-p)  # noqa: E731
        per_member, stepped = [], []
        for head in members:
            state, p = head.initial_state(), []
            for f in features_per_frame:
                q, state = head.step(f, state)
                p.append(q)
            per_member.append(logit(torch.cat(p)))
        state = merged.initial_state()
        for f in features_per_frame:
            q, state = merged.step(f, state)
            stepped.append(q)
    assert torch.allclose(logit(torch.cat(stepped)), torch.stack(per_member).mean(0), atol=1e-5)
    assert not torch.allclose(per_member[0], per_member[1])  # the members differ, so the mean is a real test


def test_merging_heads_of_different_settings_is_refused():
    a = TemporalHead(GONetTConfig(image_size=32, width=8, latent=16))
    b = TemporalHead(GONetTConfig(image_size=32, width=8, latent=16, hidden=8))
    with pytest.raises(ValueError, match="same settings"):
        merge_temporal_heads([a, b])
    with pytest.raises(ValueError, match="no heads"):
        merge_temporal_heads([])


def test_temporal_head_gradients_reach_every_parameter():
    model = build_gonet_t(GONetTConfig(image_size=32, width=8, latent=16))
    model(torch.rand(2, 3, 3, 32, 32)).sum().backward()
    for name, param in model.head.named_parameters():
        assert param.grad is not None and torch.isfinite(param.grad).all(), name


def test_residual_energies_point_to_the_side_of_the_residual():
    residual = torch.zeros(1, 3, 30, 30)
    residual[:, :, 20:, :8] = 1.0  # something the generator missed, low and on the image's left
    left, centre, right = residual_energies(residual)[0]
    assert left > centre and left > right
    upper = torch.zeros(1, 3, 30, 30)
    upper[:, :, :10, 22:] = 1.0  # above the horizon: ignored
    assert residual_energies(upper).abs().sum() == 0


def test_gonet_t_counts_at_the_paper_size():
    info = count_model("gonet-t", image_size=128, width=64, channels=3)
    # Counted on the module: ~16.08 M parameters, ~1.669 G multiply-adds per 128x128 frame
    # (InvGen, Gen and two passes of Dis's conv stack dominate).
    assert 15.5e6 < info["params"] < 16.5e6
    assert 1.60e9 < info["macs"] < 1.75e9
    parts = info["parts"]
    assert parts["dis"]["macs"] > parts["invgen"]["macs"]  # Dis runs twice
    assert sum(p["macs"] for p in parts.values()) == info["macs"]
