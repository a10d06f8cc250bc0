# torchrl tensorboard logger
backend: tensorboard
