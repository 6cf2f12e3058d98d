"""Device names: auto, cpu, cuda[:N]; one clear error where the device is absent."""

import pytest
import torch

from pirlnav.devices import DeviceError, autocast, resolve_device


def test_auto_and_cpu():
    assert resolve_device("cpu") == torch.device("cpu")
    want = "cuda" if torch.cuda.is_available() else "cpu"
    assert resolve_device("auto").type == want
    assert resolve_device(torch.device("cpu")) == torch.device("cpu")


@pytest.mark.parametrize("bad", ["gpu", "cuda:x", "cuda:-1", ""])
def test_malformed_names_are_one_line(bad):
    with pytest.raises(DeviceError) as e:
        resolve_device(bad)
    assert "expected auto, cpu, cuda or cuda:N" in str(e.value) or "CUDA" in str(e.value)
    assert "\n" not in str(e.value)


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_cuda_where_there_is_none():
    for name in ("cuda", "cuda:0"):
        with pytest.raises(DeviceError, match="CUDA is not available"):
            resolve_device(name)


def test_autocast_is_off_on_cpu():
    with autocast(torch.device("cpu"), amp=True):
        y = torch.ones(2, 2) @ torch.ones(2, 2)
    assert y.dtype == torch.float32
