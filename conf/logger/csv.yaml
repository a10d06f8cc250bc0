# torchrl csv logger
backend: csv
project: lrgp_torchrl
