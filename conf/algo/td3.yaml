# TD3 (paper Table 3): exploration noise 0.1, target noise 0.2 clipped at 0.5, delayed actor.
name: td3
exploration_noise: 0.1
policy_noise: 0.2
noise_clip: 0.5
policy_delay: 2
