"""An outside image encoder for probe: φ(s, g) = W [resnet18(s); resnet18(g)], exported to ONNX.

    python docs/examples/resnet18_encoder.py --out resnet18.onnx            # random init, 32-d
    probe neighbours --env visual-humanoidmaze --reference backward-walk --encoder resnet18=resnet18.onnx

The ONNX file follows probe's image contract (docs/encoders.md): inputs ``s`` and ``g`` uint8
[N, 64, 64, 3] (NHWC, OGBench's frames as stored, the batch dynamic), output φ(s, g) float32 [N, d].
Everything a model needs between those bytes and its own input happens inside the graph: the
uint8 → float conversion, ImageNet's mean and std, the NHWC → NCHW permute.

The trunk is torchvision's ResNet-18 (``torchvision.models.resnet18(weights=None)``) when torchvision
imports, else :class:`ResNet18` below, a copy of torchvision's layout (BasicBlock, [2, 2, 2, 2], 7×7/2
stem, 3×3/2 max-pool, adaptive average pool, torchvision's parameter names and initialisation), so
that a torchvision state dict loads into it unchanged. Its weights are random (nothing can be
downloaded here); with your own pretrained weights, pass ``--weights FILE`` (a state dict saved
with ``torch.save(model.state_dict(), FILE)``; loaded with ``weights_only=True``).

Why two towers and not stacked channels: a pretrained image encoder takes one RGB frame (its stem
has 3 input channels), so s and g go through it one at a time, sharing its weights, and the goal
representation is a linear map of the two 512-wide features. probe's own CNN φ stacks [s; g] on
the channel axis (OGBench's visual HIQL goal encoder) because it is trained from scratch; stacking
would throw away the stem's pretrained weights for the second frame.
"""

from __future__ import annotations

import argparse
import contextlib
import io
from pathlib import Path

import torch
from torch import nn

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
FEATURES = 512  # ResNet-18's pooled feature width (fc's input)


def conv3x3(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    """torchvision's 3×3 convolution (padding 1, no bias)."""
    return nn.Conv2d(cin, cout, kernel_size=3, stride=stride, padding=1, bias=False)


class BasicBlock(nn.Module):
    """torchvision's BasicBlock: two 3×3 convolutions with batch norm and an identity (or 1×1) shortcut."""

    expansion = 1

    def __init__(self, cin: int, cout: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = conv3x3(cin, cout, stride)
        self.bn1 = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = conv3x3(cout, cout)
        self.bn2 = nn.BatchNorm2d(cout)
        self.downsample = downsample
        self.stride = stride

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """relu(bn2(conv2(relu(bn1(conv1(x))))) + shortcut(x))."""
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        return self.relu(self.bn2(self.conv2(out)) + identity)


class ResNet18(nn.Module):
    """torchvision's ``resnet18``: stem conv 7×7/2 (64) + bn + relu + max-pool 3×3/2, four stages of two
    BasicBlocks (64, 128, 256, 512; stride 2 from the second), adaptive average pool, fc to ``num_classes``."""

    def __init__(self, num_classes: int = 1000):
        super().__init__()
        self.inplanes = 64
        self.conv1 = nn.Conv2d(3, 64, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.layer1 = self._make_layer(64, 2)
        self.layer2 = self._make_layer(128, 2, stride=2)
        self.layer3 = self._make_layer(256, 2, stride=2)
        self.layer4 = self._make_layer(512, 2, stride=2)
        self.avgpool = nn.AdaptiveAvgPool2d((1, 1))
        self.fc = nn.Linear(512 * BasicBlock.expansion, num_classes)
        for m in self.modules():  # torchvision's initialisation
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.constant_(m.weight, 1)
                nn.init.constant_(m.bias, 0)

    def _make_layer(self, planes: int, blocks: int, stride: int = 1) -> nn.Sequential:
        downsample = None
        if stride != 1 or self.inplanes != planes:
            downsample = nn.Sequential(nn.Conv2d(self.inplanes, planes, kernel_size=1, stride=stride, bias=False),
                                       nn.BatchNorm2d(planes))
        layers = [BasicBlock(self.inplanes, planes, stride, downsample)]
        self.inplanes = planes
        layers += [BasicBlock(planes, planes) for _ in range(1, blocks)]
        return nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Class logits of float images [N, 3, H, W]."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return self.fc(torch.flatten(self.avgpool(x), 1))


def resnet18() -> nn.Module:
    """A randomly initialised ResNet-18: torchvision's own when it imports, else :class:`ResNet18`."""
    try:
        import torchvision
    except Exception:  # absent, or a build whose C ops do not register against this torch
        return ResNet18()
    return torchvision.models.resnet18(weights=None)


class ImagePairEncoder(nn.Module):
    """φ(s, g) = W [f(s); f(g)] for uint8 frames [N, 64, 64, 3], f = ``trunk`` without its fc (512 wide)."""

    def __init__(self, trunk: nn.Module, dim: int = 32):
        super().__init__()
        trunk.fc = nn.Identity()  # the pooled 512-wide features
        self.trunk = trunk
        self.head = nn.Linear(2 * FEATURES, dim)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1))

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """f(x): uint8 NHWC frames to the trunk's features, converted inside the model."""
        x = x.permute(0, 3, 1, 2).float() / 255.0
        return self.trunk((x - self.mean) / self.std)

    def forward(self, s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """φ(s, g), [N, dim] float32."""
        return self.head(torch.cat([self.features(s), self.features(g)], dim=1))


def build(dim: int = 32, seed: int = 0, weights: str | Path | None = None) -> ImagePairEncoder:
    """The encoder in eval mode (batch norm uses its running statistics): random weights of ``seed``, or the
    trunk's state dict in ``weights``."""
    torch.manual_seed(seed)
    trunk = resnet18()
    if weights is not None:
        state = torch.load(weights, map_location="cpu", weights_only=True)
        trunk.load_state_dict(state)
    return ImagePairEncoder(trunk, dim).eval()


def export(model: nn.Module, out: str | Path) -> Path:
    """``model`` to a single ONNX file: inputs s, g uint8 [N, 64, 64, 3], output phi [N, d], batch dynamic."""
    example = tuple(torch.zeros(2, 64, 64, 3, dtype=torch.uint8) for _ in range(2))
    batch = torch.export.Dim("batch")
    with torch.no_grad(), contextlib.redirect_stdout(io.StringIO()):
        torch.onnx.export(model, example, str(out), input_names=["s", "g"], output_names=["phi"],
                          dynamic_shapes=({0: batch}, {0: batch}), dynamo=True, external_data=False)
    return Path(out)


def main(argv: list[str] | None = None) -> int:
    """Build, export and say what was written."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="the .onnx file to write")
    p.add_argument("--dim", type=int, default=32, help="width of φ (default 32)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random initialisation")
    p.add_argument("--weights", default=None, help="a ResNet-18 state dict (torch.save(model.state_dict(), FILE))")
    args = p.parse_args(argv)
    model = build(args.dim, args.seed, args.weights)
    path = export(model, args.out)
    params = sum(t.numel() for t in model.parameters())
    print(f"wrote {path}: phi(s, g) = linear([resnet18(s); resnet18(g)]), {params} parameters, inputs s, g uint8 "
          f"[N, 64, 64, 3], output [N, {args.dim}]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
