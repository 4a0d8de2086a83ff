# DQNLoss(double_dqn=True, delay_value=True)
gamma: 0.99
n_steps: 1                  # n-step returns (MultiStep postproc) when > 1
loss_function: l2
target_update: hard         # hard | soft
hard_update_interval: 1000  # gradient steps between target copies (hard)
soft_update_tau: 0.005      # soft
max_grad_norm: 10.0
demo_weight: 0.0            # DQfD margin loss on env.planner_hint's actions (0: off)
demo_margin: 0.8            # the margin a demonstrated action's Q-value must win by
