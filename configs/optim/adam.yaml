# First-order baseline: Adam on shuffled mini-batches, same early stopping as LM.
name: adam
lr: 1.0e-2
batch_size: 1024
epochs: 1000
max_fail: 20       # mini-batch epochs are noisy: more patience than trainlm's 6
min_delta: 1.0e-3
time: null
goal: 0.0
min_grad: 0.0      # LM only
