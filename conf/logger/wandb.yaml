# torchrl wandb logger
backend: wandb
project: lrgp_torchrl
