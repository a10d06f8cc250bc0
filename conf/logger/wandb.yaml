# torchrl wandb logger
backend: wandb
