# Built-in model card: resnet18. params/gflops are measured from perception.nets at input.size
# (gflops = multiply-accumulates x 1e-9, the papers' convention); tests keep them in sync.
name: resnet18
version: 0.1.0
task: depth
architecture: resnet18
description: ResNet-18 encoder + Monodepth2-style multi-scale decoder (baseline)
params: 14329236
gflops: 8.013
input:
  size: [640, 192]
  multiple: 32
  color: rgb
  mean: [0.45, 0.45, 0.45]
  std: [0.225, 0.225, 0.225]
  resize: stretch
output: {kind: disparity, min_depth: 0.1, max_depth: 100.0, relative: true}
weights: {status: untrained, seed: 0, checkpoint: null}
licence: MIT (this implementation); no trained weights shipped
training_data: 'none: seeded random initialisation (torch.manual_seed(0)); train or load a checkpoint for real depth'
paper: Godard et al., Digging into Self-Supervised Monocular Depth Estimation, ICCV 2019
