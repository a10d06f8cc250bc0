from .timing import PhaseTimer

__all__ = ["PhaseTimer"]
