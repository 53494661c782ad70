"""Which PyTorch device a command may run on: checked once, before any work, in one line."""

from __future__ import annotations

import re

import torch


def check_device(device: str, where: str = "--device") -> str:
    """`device` if this PyTorch can run on it: cpu, cuda, or cuda:N for one of the GPUs it sees; else
    ValueError naming `where` and what this machine has."""
    device = str(device)
    if device == "cpu":
        return device
    if not re.fullmatch(r"cuda(:\d+)?", device):
        raise ValueError(f"{where} {device}: a device is cpu, cuda or cuda:N")
    seen = torch.cuda.device_count() if torch.cuda.is_available() else 0
    if seen == 0:
        raise ValueError(f"{where} {device}: this PyTorch build sees no CUDA device (use {where} cpu)")
    index = int(device.partition(":")[2] or 0)
    if index >= seen:
        raise ValueError(f"{where} {device}: this machine has {seen} CUDA device(s), cuda:0 to cuda:{seen - 1}")
    return device
