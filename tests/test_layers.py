"""Shared network pieces (vita_bench/policies/common/layers.py): WindowConv1d is nn.Conv1d."""

import pytest
import torch
from torch import nn

from vita_bench.policies.common.layers import WindowConv1d


@pytest.mark.parametrize("c_in, c_out, kernel, stride, pad, length", [
    (3, 8, 5, 2, 2, 16),   # VITA's action encoder
    (8, 16, 5, 1, 2, 16),  # a U-Net block
    (16, 16, 3, 2, 1, 8),  # the U-Net's downsample
    (16, 4, 1, 1, 0, 4),   # a 1x1 projection
    (4, 4, 3, 1, 0, 7),    # no padding, odd length
])
def test_window_conv1d_is_the_convolution_forward_and_backward(c_in, c_out, kernel, stride, pad, length):
    torch.manual_seed(0)
    window = WindowConv1d(c_in, c_out, kernel, stride=stride, padding=pad)
    conv = nn.Conv1d(c_in, c_out, kernel, stride=stride, padding=pad)
    conv.load_state_dict(window.state_dict())  # same parameters, same keys
    x = torch.randn(6, c_in, length, requires_grad=True)
    x_ref = x.detach().clone().requires_grad_(True)
    out, ref = window(x), conv(x_ref)
    torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-5)
    grad = torch.randn_like(ref)
    out.backward(grad)
    ref.backward(grad)
    torch.testing.assert_close(x.grad, x_ref.grad, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(window.weight.grad, conv.weight.grad, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(window.bias.grad, conv.bias.grad, rtol=1e-4, atol=1e-4)


def test_window_conv1d_refuses_what_it_does_not_compute():
    with pytest.raises(ValueError, match="groups=1"):
        WindowConv1d(4, 4, 3, groups=2)
    with pytest.raises(ValueError, match="groups=1"):
        WindowConv1d(4, 4, 3, padding="same")
