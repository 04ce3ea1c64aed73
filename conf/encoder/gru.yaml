# GRU context encoder via TorchRL's GRUModule: the recurrent model-free baseline (same heads).
name: gru
core: gru
inputs: oar            # o: observation, a: previous action, r: previous reward, d: dt (Table 8)
hidden_size: 128       # each env's task family (conf/task_family/) sets this and the embeddings
context_size: 64
features: params       # how actor/critic read the context: params | mean | sample
method: euler          # euler | midpoint | heun | rk4 | dopri5
steps: 1
dt: 0.1                # constant interval on regular tasks (paper: 0.1)
use_env_dt: false      # read the env's per-step interval instead (irregular tasks)
shared: false          # one encoder for actor and critic (Table 7 ablation)
initial_state: zero    # state at a slice start: zero | stored
burn_in: 0             # steps of burn-in before each slice
kl_weight: 0.5         # lambda
kl_prior: previous     # previous | standard
kl_reduction: sum      # sum over time | mean
target_encoders: true  # target critic (TD3: and actor) keep a Polyak copy of their encoder
observation_embedding: 32   # 0 for action or reward: that input is not fed
action_embedding: 16
reward_embedding: 16
frame_stack: 1         # env modifier
full_observation: false
