# Built-in model card: rtsmono-s. params/gflops are measured from perception.nets at input.size
# (gflops = multiply-accumulates x 1e-9, the papers' convention); tests keep them in sync.
name: rtsmono-s
version: 0.1.0
task: depth
architecture: rtsmono-s
description: 'RTS-Mono S: Lite-Mono base encoder + sparse-fusion decoder (SDecoder)'
params: 3027001
gflops: 6.03
input:
  size: [640, 192]
  multiple: 16
  color: rgb
  mean: [0.45, 0.45, 0.45]
  std: [0.225, 0.225, 0.225]
  resize: stretch
output: {kind: disparity, min_depth: 0.1, max_depth: 100.0, relative: true}
weights: {status: untrained, seed: 0, checkpoint: null}
licence: MIT (this implementation); no trained weights shipped
training_data: 'none: seeded random initialisation (torch.manual_seed(0)); train or load a checkpoint for real depth'
paper: Cheng et al., RTS-Mono, 2025
