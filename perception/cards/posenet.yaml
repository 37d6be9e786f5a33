# Built-in model card: posenet. params/gflops are measured from perception.nets at input.size
# (gflops = multiply-accumulates x 1e-9, the papers' convention); tests keep them in sync.
name: posenet
version: 0.1.0
task: pose
architecture: posenet
description: 'ResNet-18 PoseNet on a frame pair: axis-angle + translation (x 0.01), for self-supervised training'
params: 12498950
gflops: 4.888
input:
  size: [640, 192]
  multiple: 32
  color: rgb
  mean: [0.45, 0.45, 0.45]
  std: [0.225, 0.225, 0.225]
  resize: stretch
output: {kind: pose, relative: true}
weights: {status: untrained, seed: 0, checkpoint: null}
licence: MIT (this implementation); no trained weights shipped
training_data: 'none: seeded random initialisation (torch.manual_seed(0)); train or load a checkpoint for real depth'
paper: Godard et al., ICCV 2019
