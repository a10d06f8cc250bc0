from .machine import auto_threads, cpu_model, describe_machine, usable_cores
from .timing import PhaseTimer

__all__ = ["PhaseTimer", "auto_threads", "cpu_model", "describe_machine", "usable_cores"]
