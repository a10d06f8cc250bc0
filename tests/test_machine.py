"""The cores a run may use (``threads=0``): CPU affinity capped by a cgroup CPU quota, and the
warning for more torch threads than cores (lrgp_torchrl/utils/machine.py)."""
from __future__ import annotations

import logging
import os
import subprocess
import sys

import torch

from lrgp_torchrl.utils import machine


def _write(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text + "\n")


def test_cgroup_v2_quota_rounds_up_and_max_is_no_limit(tmp_path):
    _write(tmp_path / "cpu.max", "150000 100000")
    assert machine.cgroup_cpu_limit(tmp_path, proc_cgroup="0::/") == 2
    _write(tmp_path / "cpu.max", "200000 100000")
    assert machine.cgroup_cpu_limit(tmp_path, proc_cgroup="0::/") == 2
    _write(tmp_path / "cpu.max", "50000 100000")  # half a core: still one thread
    assert machine.cgroup_cpu_limit(tmp_path, proc_cgroup="0::/") == 1
    _write(tmp_path / "cpu.max", "max 100000")
    assert machine.cgroup_cpu_limit(tmp_path, proc_cgroup="0::/") is None


def test_cgroup_v2_takes_the_smallest_quota_along_the_path(tmp_path):
    # the process's own cgroup has no quota, its parent slice allows 3 cores, the root 8
    _write(tmp_path / "jobs" / "run1" / "cpu.max", "max 100000")
    _write(tmp_path / "jobs" / "cpu.max", "300000 100000")
    _write(tmp_path / "cpu.max", "800000 100000")
    assert machine.cgroup_cpu_limit(tmp_path, proc_cgroup="0::/jobs/run1") == 3
    # a hybrid host mounts v2 under unified/
    hybrid = tmp_path / "hybrid"
    _write(hybrid / "unified" / "cpu.max", "400000 100000")
    assert machine.cgroup_cpu_limit(hybrid, proc_cgroup="0::/") == 4


def test_cgroup_v1_quota(tmp_path):
    _write(tmp_path / "cpu,cpuacct" / "cpu.cfs_quota_us", "300000")
    _write(tmp_path / "cpu,cpuacct" / "cpu.cfs_period_us", "100000")
    # a container's own cgroup is mounted at the controller's root, whatever path /proc lists
    assert machine.cgroup_cpu_limit(tmp_path, proc_cgroup="4:cpu,cpuacct:/docker/abc\n2:memory:/docker/abc") == 3
    _write(tmp_path / "cpu,cpuacct" / "cpu.cfs_quota_us", "-1")  # no quota
    assert machine.cgroup_cpu_limit(tmp_path, proc_cgroup="4:cpu,cpuacct:/docker/abc") is None


def test_no_cgroup_files_no_limit(tmp_path):
    assert machine.cgroup_cpu_limit(tmp_path, proc_cgroup="0::/\n1:cpu:/\n3:cpuset:/") is None
    assert machine.cgroup_cpu_limit(tmp_path, proc_cgroup="garbage") is None
    assert machine.cgroup_cpu_limit(tmp_path, proc_cgroup="") is None


def test_usable_cores_is_capped_by_the_quota(monkeypatch):
    affinity = os.sched_getaffinity(0)
    monkeypatch.setattr(machine, "cgroup_cpu_limit", lambda: 1)
    assert machine.usable_cores() == 1
    assert machine.auto_threads() == 1
    monkeypatch.setattr(machine, "cgroup_cpu_limit", lambda: None)
    assert machine.usable_cores() == len(affinity)
    monkeypatch.setattr(machine, "cgroup_cpu_limit", lambda: 10_000)
    assert machine.usable_cores() == len(affinity)


def test_more_threads_than_cores_warns_once_and_sets_them(monkeypatch, caplog):
    before = torch.get_num_threads()
    monkeypatch.setattr(machine, "usable_cores", lambda: 2)
    monkeypatch.setattr(machine, "_warned", set())
    try:
        with caplog.at_level(logging.WARNING, logger=machine.__name__):
            assert machine.set_torch_threads(3) == 3
            assert torch.get_num_threads() == 3
            machine.set_torch_threads(3)  # the training loop sets the resolved number again: no second warning
        warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
        assert len(warnings) == 1 and "threads=3 is more than the 2 core(s)" in warnings[0].getMessage()
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger=machine.__name__):
            assert machine.set_torch_threads(0) == 2  # auto: the usable cores, no warning
            assert machine.set_torch_threads(2) == 2
        assert not [r for r in caplog.records if r.levelno == logging.WARNING]
        with caplog.at_level(logging.WARNING, logger=machine.__name__):
            assert machine.set_torch_threads(2, jobs_side_by_side=2) == 2  # 2 jobs x 2 threads on 2 cores
            assert machine.set_torch_threads(0, jobs_side_by_side=2) == 1  # auto: one each, no warning
        warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
        assert len(warnings) == 1 and "threads=2 in each of 2 jobs side by side" in warnings[0]
    finally:
        torch.set_num_threads(before)


def test_machine_module_does_not_import_torch():
    # config validation counts cores before torch is loaded (config errors answer in under a second)
    code = "import sys, lrgp_torchrl.utils.machine as m; m.usable_cores(); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_describe_machine_names_the_usable_cores_when_fewer(monkeypatch):
    monkeypatch.setattr(machine.os, "cpu_count", lambda: 64)
    monkeypatch.setattr(machine, "usable_cores", lambda: 2)
    assert "64 cores (2 usable)" in machine.describe_machine()
    monkeypatch.setattr(machine, "usable_cores", lambda: 64)
    assert "64 cores, torch" in machine.describe_machine()


ZEN2 = "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 23\nmodel\t\t: 49\nmodel name\t: AMD EPYC\nstepping\t: 0\n\n"
ZEN5 = "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 26\nmodel\t\t: 2\nmodel name\t: AMD EPYC\nstepping\t: 1\n\n"


def test_cpu_id_tells_apart_cpus_of_one_model_name():
    # both report only "AMD EPYC" as their model name
    assert machine.cpu_id(ZEN2) == "family 23 model 49 stepping 0"
    assert machine.cpu_id(ZEN5) == "family 26 model 2 stepping 1"
    # the first processor's block only; no family (another architecture): None
    assert machine.cpu_id(ZEN5 + ZEN2.replace("26", "99")) == "family 26 model 2 stepping 1"
    assert machine.cpu_id("processor\t: 0\nBogoMIPS\t: 50.00\nCPU implementer\t: 0x41\n\n") is None


def test_describe_machine_names_the_cpu_family_and_torchs_vector_isa(monkeypatch):
    import torch

    monkeypatch.setattr(machine, "cpu_id", lambda: "family 26 model 2 stepping 1")
    line = machine.describe_machine()
    assert line.startswith(f"{machine.cpu_model()} (family 26 model 2 stepping 1, torch's CPU kernels "
                           f"{torch.backends.cpu.get_cpu_capability()}), ")
    monkeypatch.setattr(machine, "cpu_id", lambda: None)
    assert machine.describe_machine().startswith(f"{machine.cpu_model()} (torch's CPU kernels ")
