import pytest
import torch
from torch import nn

from walkaid.errors import UserError
from walkaid.evaluate.resnet import ResNet, imagenet_input, load_resnet


def test_resnet_has_torchvisions_keys_and_parameter_counts():
    r50 = ResNet(50)
    keys = set(r50.state_dict())
    for key in ("conv1.weight", "bn1.running_mean", "layer1.0.downsample.0.weight", "layer1.0.downsample.1.num_batches_tracked",
                "layer3.5.conv2.weight", "layer4.2.bn3.bias", "fc.weight", "fc.bias"):
        assert key in keys
    assert "layer3.6.conv1.weight" not in keys  # ResNet-50 has 6 blocks in layer3
    assert sum(p.numel() for p in r50.parameters()) == 25_557_032  # torchvision's resnet50
    assert sum(p.numel() for p in ResNet(152).parameters()) == 60_192_808  # torchvision's resnet152


def test_load_resnet_round_trips_and_rejects_wrong_files(tmp_path):
    torch.manual_seed(0)
    model = ResNet(50).eval()
    torch.save(model.state_dict(), tmp_path / "r50.pt")
    loaded = load_resnet(tmp_path / "r50.pt", 50)
    x = imagenet_input(torch.rand(2, 3, 32, 32) * 2 - 1, 64)
    assert x.shape == (2, 3, 64, 64)
    with torch.no_grad():
        assert torch.allclose(loaded.features(x), model.features(x)) and loaded.features(x).shape == (2, 2048)
    with pytest.raises(UserError, match="not ResNet-152"):
        load_resnet(tmp_path / "r50.pt", 152)
    with pytest.raises(UserError, match="no such"):
        load_resnet(tmp_path / "missing.pt", 50)
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(UserError, match=r"junk.pt: not a readable state-dict file: not a torch file \(.*resnet50\(\)"):
        load_resnet(tmp_path / "junk.pt", 50)
    torch.save(model, tmp_path / "whole-model.pt")  # the model, not its state dict: torch's paragraph, cut mid-word, before
    with pytest.raises(UserError) as refused:
        load_resnet(tmp_path / "whole-model.pt", 50)
    assert str(refused.value).endswith("a pickle that the safe loader refuses (it takes only tensors and plain values)")
    torch.jit.save(torch.jit.script(nn.Linear(2, 1)), tmp_path / "scripted.pt")  # torch's "Cannot use weights_only ..."
    with pytest.raises(UserError, match=r"scripted.pt: not a readable state-dict file: a TorchScript model \(torch.jit.save\), not tensors \(.*resnet50\(\)"):
        load_resnet(tmp_path / "scripted.pt", 50)
