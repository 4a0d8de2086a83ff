# torchrl.record.loggers.get_logger: csv | tensorboard | wandb
backend: csv
experiment_name: dqn
