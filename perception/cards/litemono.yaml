# Built-in model card: litemono. params/gflops are measured from perception.nets at input.size
# (gflops = multiply-accumulates x 1e-9, the papers' convention); tests keep them in sync.
# Written by `python -m flights.model_release` from a finished `uavdepth train` run.
name: litemono
version: 0.1.0
task: depth
architecture: litemono
description: 'Lite-Mono (base): encoder [48,80,128]x[4,4,10] with Lite-Mono''s decoder'
params: 3074747
gflops: 1.254
input:
  size: [320, 96]
  multiple: 16
  color: rgb
  mean: [0.45, 0.45, 0.45]
  std: [0.225, 0.225, 0.225]
  resize: stretch
output: {kind: disparity, min_depth: 1.0, max_depth: 1000.0, relative: true}
weights: {status: trained, seed: 0, checkpoint: weights/litemono.pt, onnx: weights/litemono-320x96.onnx}
licence: MIT (this implementation and these weights, trained by the uavdepth authors)
training_data: simulated city flights of uavdepth's own sim; see training.data
paper: Zhang et al., Lite-Mono, CVPR 2023
heldout_metrics: {abs_rel: 0.1882, sq_rel: 3.3288, rmse: 10.3315, rmse_log: 0.2156, a1: 0.7568, a2: 0.9184, a3: 0.9665, frames: 825}
training:
  data: 'uavdepth sim flights (python -m flights.training_data): w1-corridor, w1-orbit, w1-streets, w1-survey, w2-corridor,
    w2-orbit, w2-streets, w2-survey, w3-corridor, w3-orbit, w3-streets, w3-survey; held out: world 7 (w7-corridor, w7-orbit,
    w7-streets, every 5th frame at least 10 m above home)'
  recipe: 'self-supervised (RTS-Mono''s loss: photometric min-reprojection with auto-masking, edge-aware smoothness, cross-scale
    consistency on 4 of each batch), poses record, triplets at least 4 m apart (steps 1-4500), 2 m apart (steps 4501-6000),
    Adam lr 0.0002 cosine, batch 12, precision fp32 (steps 1-4111), bf16 autocast (steps 4112-6000), depth range 1-1000 m,
    seed 0'
  resolution: [320, 96]
  steps: 6000
  wall_time_s: 18018  # 15,130 s to step 4,500 (the sum of its logged step times: two pauses for other work left out), then 2,888 s for steps 4,501-6,000
  hardware: 'steps 1-4111: 2 cores of AMD EPYC, no GPU, fp32; steps 4112-6000: 2 cores of AMD EPYC, no GPU, bf16 autocast'
