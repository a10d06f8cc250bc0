# torchrl tensorboard logger
backend: tensorboard
project: lrgp_torchrl
