from .machine import auto_threads, cgroup_cpu_limit, cpu_id, cpu_model, describe_machine, set_torch_threads, usable_cores
from .timing import PhaseTimer

__all__ = ["PhaseTimer", "auto_threads", "cgroup_cpu_limit", "cpu_id", "cpu_model", "describe_machine", "set_torch_threads", "usable_cores"]
