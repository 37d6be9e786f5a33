# Built-in model card: litemono-tiny. params/gflops are measured from perception.nets at input.size
# (gflops = multiply-accumulates x 1e-9, the papers' convention); tests keep them in sync.
name: litemono-tiny
version: 0.1.0
task: depth
architecture: litemono-tiny
description: 'Lite-Mono tiny: CDC + LGFI encoder [32,64,128]x[4,4,7] with Lite-Mono''s decoder'
params: 2147659
gflops: 2.829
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
paper: Zhang et al., Lite-Mono, CVPR 2023
