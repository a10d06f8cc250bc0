# torchrl csv logger
