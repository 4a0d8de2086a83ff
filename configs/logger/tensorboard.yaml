backend: tensorboard
experiment_name: dqn
