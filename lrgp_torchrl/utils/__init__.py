from .machine import cpu_model, describe_machine
from .timing import PhaseTimer

__all__ = ["PhaseTimer", "cpu_model", "describe_machine"]
