# Built-in model card: rtsmono-xs. params/gflops are measured from perception.nets at input.size
# (gflops = multiply-accumulates x 1e-9, the papers' convention); tests keep them in sync.
# Written by `python -m flights.model_release` from a finished `uavdepth train` run.
name: rtsmono-xs
version: 0.1.0
task: depth
architecture: rtsmono-xs
description: 'RTS-Mono XS: Lite-Mono-small encoder + sparse-fusion decoder (SDecoder)'
params: 2429113
gflops: 1.436
input:
  size: [320, 96]
  multiple: 16
  color: rgb
  mean: [0.45, 0.45, 0.45]
  std: [0.225, 0.225, 0.225]
  resize: stretch
output: {kind: disparity, min_depth: 1.0, max_depth: 1000.0, relative: true}
weights: {status: trained, seed: 0, checkpoint: weights/rtsmono-xs.pt, onnx: weights/rtsmono-xs-320x96.onnx}
licence: MIT (this implementation and these weights, trained by the uavdepth authors)
training_data: simulated city flights of uavdepth's own sim; see training.data
paper: 'Cheng et al., RTS-Mono: A Real-Time Self-Supervised Monocular Depth Estimation Method for Real-World Deployment, 2025'
heldout_metrics: {abs_rel: 0.1604, sq_rel: 2.7328, rmse: 8.99, rmse_log: 0.1862, a1: 0.816, a2: 0.9416, a3: 0.9742, frames: 825}
training:
  data: 'uavdepth sim flights (python -m flights.training_data): w1-corridor, w1-orbit, w1-streets, w1-survey, w2-corridor,
    w2-orbit, w2-streets, w2-survey, w3-corridor, w3-orbit, w3-streets, w3-survey; held out: world 7 (w7-corridor, w7-orbit,
    w7-streets, every 5th frame at least 10 m above home)'
  recipe: 'self-supervised (RTS-Mono''s loss: photometric min-reprojection with auto-masking, edge-aware smoothness, cross-scale
    consistency on 4 of each batch), poses record, triplets at least 1 m apart (steps 1-658), 4 m apart (steps 659-4500),
    2 m apart (steps 4501-6000), Adam lr 0.0002 cosine, batch 12, precision bf16 autocast (steps 1-1500), fp32 (steps 1501-4500),
    bf16 autocast (steps 4501-6000), depth range 1-1000 m, seed 0'
  resolution: [320, 96]
  steps: 6000
  wall_time_s: 19850.1
  hardware: 'steps 1-1500: 2 cores of Intel(R) Xeon(R) Processor, no GPU, bf16 autocast; steps 1501-4500: 2 cores of AMD EPYC,
    no GPU, fp32; steps 4501-6000: 2 cores of AMD EPYC, no GPU, bf16 autocast'
