"""Training the paper's RL low level: the batched MuJoCo env, rewards, randomization, commands, the teacher, PPO, evaluation."""
