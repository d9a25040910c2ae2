"""The DDPG agent: stacked networks, replay, observation statistics, parameter noise, envs."""
