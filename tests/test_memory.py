"""croprl.sim.memory: the step's big buffers come back from the heap, not from fresh pages."""

from __future__ import annotations

import os
import resource
import subprocess
import sys

import pytest
import torch

from croprl.sim.memory import keep_freed_memory


def test_a_freed_history_sized_buffer_comes_back_without_page_faults():
    if not keep_freed_memory():
        pytest.skip("not glibc, or the environment sets the allocator")
    size = 1024 * 3 * 30 * 30  # float32: one step's frame history at 1024 environments, 11 MB
    torch.empty(size).fill_(1.0)  # the first one faults its pages in
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(20):
        torch.empty(size).fill_(1.0)  # freed at once, as the last step's history is
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
    assert faults < 20 * size * 4 / 4096 / 10  # unmapped on free, each would fault its 2 700 pages again


def test_keep_freed_memory_leaves_a_users_allocator_settings_alone():
    env = {**os.environ, "MALLOC_TRIM_THRESHOLD_": "1000000"}
    code = "from croprl.sim.memory import keep_freed_memory; print(keep_freed_memory())"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_building_perception_is_enough_for_the_step_buffers(tmp_path):
    if not keep_freed_memory():
        pytest.skip("not glibc, or the environment sets the allocator")
    code = (
        "import resource, torch\n"
        "from croprl.sim.perception import Perception\n"
        "from croprl.world import make_world\n"
        "Perception(make_world(), 2)\n"
        "torch.empty(1024 * 2700).fill_(1.0)\n"
        "before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
        "for _ in range(20):\n"
        "    torch.empty(1024 * 2700).fill_(1.0)\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert int(out.stdout.strip()) < 20 * 2700 // 10
