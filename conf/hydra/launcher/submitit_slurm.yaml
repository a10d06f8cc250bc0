# SLURM sweeps with hydra-submitit-launcher (not installed by default: `pip install -e ".[sweeps]"`
# or `pip install hydra-submitit-launcher`), one SLURM job per run of the sweep:
#   python train.py -m hydra/launcher=submitit_slurm hydra.launcher.partition=<partition> seed=0,1,2,3,4
# Every key below is one of the plugin's SlurmQueueConf (hydra-submitit-launcher 1.2, see
# https://hydra.cc/docs/plugins/submitit_launcher); change the placeholders for your cluster here
# or per command (hydra.launcher.<key>=<value>). The file carries the plugin's config name, so
# Hydra validates it against the plugin's schema ("automatic schema matching": a deprecation
# warning at start-up, and a misspelt key fails).
_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher
# where submitit writes each job's sbatch script, stdout/stderr and pickles (%j: the job id)
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
# PLACEHOLDER: the partition to submit to, e.g. hydra.launcher.partition=cpu (null: the cluster's
# default partition)
partition: null
# PLACEHOLDER: wall-clock limit per run in minutes (time one run first: summary.json's
# wall_time_s). A run that hits the limit continues with `python train.py resume=<its run dir>`.
timeout_min: 240
# PLACEHOLDER: cores per run. train.py uses `threads` torch threads (1 by default): more cores
# only help with train.num_envs > 1 or threads > 1.
cpus_per_task: 2
# PLACEHOLDER: memory per node in GB
mem_gb: 4
# GPUs per node (the networks are small: CPU runs are the default; set 1 with device=cuda)
gpus_per_node: null
nodes: 1
tasks_per_node: 1
name: ${hydra.job.name}
# optional cluster settings (null: not passed to sbatch)
qos: null
account: null
constraint: null
exclude: null
gres: null
comment: null
# resubmissions after a timeout (0: none)
max_num_timeout: 0
# seconds between SIGUSR1 and the time limit
signal_delay_s: 120
# at most this many jobs of the sweep's job array run at once
array_parallelism: 64
# shell lines run in the sbatch script before the job, e.g. activating the environment:
# setup: ["source ~/lrgp_torchrl/.venv/bin/activate", "export RL_LOGGING_LEVEL=WARNING"]
setup: null
# further sbatch options, e.g. {mail-user: me@example.org, mail-type: END}
additional_parameters: {}
