"""The deploy graph (BatchNorm folded, sub-pixel generator) computes what the nets compute."""

import torch

from walkaid.export.graph import build_step_model
from walkaid.nets import FeatureExtractor, GONetT, residual_energies

from .tiny_gonet import synthetic_images, to_frames


def test_step_model_matches_the_nets_frame_by_frame(tiny_nets):
    model = build_step_model(tiny_nets)
    extractor = FeatureExtractor(tiny_nets["gen"], tiny_nets["invgen"], tiny_nets["dis"]).eval()
    frames = to_frames(synthetic_images(4, True, 3)).split(1)
    with torch.no_grad():
        h, c = model.initial_state()
        state = tiny_nets["temporal"].initial_state()
        for x in frames:
            p, h, c, energies, generated = model.step(x, h, c)
            features = extractor(x)
            p_ref, state = tiny_nets["temporal"].step(features, state)
            torch.testing.assert_close(p, p_ref, atol=1e-5, rtol=0)
            torch.testing.assert_close(energies, residual_energies(features.residual), atol=1e-5, rtol=0)
            torch.testing.assert_close(generated, features.generated, atol=1e-5, rtol=0)
            torch.testing.assert_close(h, state[0], atol=1e-5, rtol=0)


def test_scripted_step_carried_across_frames_equals_the_sequence_forward(tiny_nets):
    net = GONetT(FeatureExtractor(tiny_nets["gen"], tiny_nets["invgen"], tiny_nets["dis"]), tiny_nets["temporal"]).eval()
    images = to_frames(synthetic_images(6, False, 4))
    scripted = torch.jit.script(build_step_model(tiny_nets))
    with torch.no_grad():
        expected = net(images.unsqueeze(0))[0]  # (T,)
        h, c = scripted.initial_state()
        got = []
        for x in images.split(1):
            p, h, c, _, _ = scripted.step(x, h, c)
            got.append(p)
    assert expected.std() > 0  # the sequence carries information frame to frame
    torch.testing.assert_close(torch.cat(got), expected, atol=1e-5, rtol=0)
