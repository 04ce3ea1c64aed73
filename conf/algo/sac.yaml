# SAC (paper Table 3): automatic entropy tuning from alpha = 0.2.
name: sac
alpha_init: 0.2
policy_delay: 1
