"""lrgp_torchrl: Learning Recursive Goal Proposal (LRGP) as TorchRL components."""
__version__ = "0.1.0"
