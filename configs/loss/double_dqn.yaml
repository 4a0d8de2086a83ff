# DQNLoss(double_dqn=True, delay_value=True) (explore.config.LossConfig: gamma 0.95, 1-step,
# l2, hard target copies every 100 gradient steps, no margin loss).
