backend: wandb
experiment_name: dqn
project: explore
