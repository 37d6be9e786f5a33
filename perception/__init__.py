"""perception: depth networks — definitions, ONNX export, the torch-free runtime, training, metrics."""
