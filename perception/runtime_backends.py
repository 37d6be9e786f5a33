"""Inference backends that run one ONNX file: ONNX Runtime and OpenVINO (no torch).

Both take a float32 (N, C, H, W) array and return the first output as float32.

* ``onnxruntime`` — everywhere; execution providers in order of preference
  TensorRT, CUDA, CPU (those present in the installed build), or the ones named.
  ``threads`` sets intra-op threads (inter-op 1: one frame at a time).
* ``openvino`` — Intel CPUs (and GPUs/NPUs).  ``precision`` ``fp32`` pins f32;
  ``bf16`` runs matmuls/convs in bfloat16 on AMX / AVX512-BF16 units (about 2x
  faster here, small accuracy change — the benchmark records it); an int8 QDQ
  file runs in int8 either way.  One frame (``fly``, ``models bench``) runs on a
  static batch-1 model with one stream and the latency hint.  A batch of frames
  (``infer_batch``: replay, compare, eval) runs one frame per request on
  ``threads`` streams of one thread each (the throughput hint, an
  ``AsyncInferQueue``): on two cores that is ~1.1x the frames/s of one batch-8
  call on two threads (12 alternating blocks: 44.4 against 38.0 FPS,
  RTS-Mono-XS at 320x96), as no stream waits for the other's slowest thread.
  With ``threads=1`` a batch runs as one static-batch call.

* ``cuda`` — ONNX Runtime on CUDAExecutionProvider (CPU for what it lacks).
* ``tensorrt`` — ONNX Runtime on TensorrtExecutionProvider, then CUDA, then
  CPU; ``precision="fp16"`` builds fp16 engines (``trt_fp16_enable``), and
  engines are cached in ``$UAVDEPTH_TRT_CACHE`` (default
  ``~/.cache/uavdepth/tensorrt``) so a flight does not wait minutes for the
  first frame (``trt_engine_cache_*``, ``trt_timing_cache_*``).

``auto`` picks, in order: ONNX Runtime when it has a GPU provider (CUDA /
TensorRT), OpenVINO on an x86 CPU when the package is installed, else ONNX
Runtime on the CPU.  ``precision="auto"`` is bf16 on OpenVINO when the CPU
has bf16 matrix units (amx_bf16 or avx512_bf16), else fp32.

No GPU has been lent to this project: the CUDA and TensorRT paths are tested
for their option plumbing and their error messages only, not on hardware.
"""

from __future__ import annotations

import importlib.util
import os
import platform
import time

import numpy as np

from flights.common.errors import UserError

BACKENDS = ("auto", "onnxruntime", "openvino", "cuda", "tensorrt")
PRECISIONS = ("auto", "fp32", "bf16", "fp16")
GPU_BACKENDS = {  # backend -> the ONNX Runtime providers it runs on, in order
    "cuda": ("CUDAExecutionProvider", "CPUExecutionProvider"),
    "tensorrt": ("TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider"),
}
PROVIDER_ALIASES = {
    "cpu": "CPUExecutionProvider",
    "cuda": "CUDAExecutionProvider",
    "tensorrt": "TensorrtExecutionProvider",
    "trt": "TensorrtExecutionProvider",
}


def cpu_flags() -> set[str]:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def cpu_has_bf16() -> bool:
    return bool({"amx_bf16", "avx512_bf16"} & cpu_flags())


def openvino_installed() -> bool:
    try:
        return importlib.util.find_spec("openvino") is not None
    except (ImportError, ValueError):
        return False


def ort_gpu_providers() -> list[str]:
    import onnxruntime as ort

    have = ort.get_available_providers()
    return [p for p in ("TensorrtExecutionProvider", "CUDAExecutionProvider") if p in have]


def resolve_providers(providers) -> list[str]:
    import onnxruntime as ort

    have = ort.get_available_providers()
    if not providers:
        return ort_gpu_providers() + ["CPUExecutionProvider"]
    if isinstance(providers, str):
        providers = [p.strip() for p in providers.split(",") if p.strip()]
    out = []
    for p in providers:
        full = PROVIDER_ALIASES.get(p.lower(), p)
        if full not in have:
            raise UserError(f"execution provider {p!r} is not in this ONNX Runtime build; available: {', '.join(have)}")
        out.append(full)
    if "CPUExecutionProvider" not in out:
        out.append("CPUExecutionProvider")
    return out


def trt_cache_dir() -> str:
    return os.environ.get("UAVDEPTH_TRT_CACHE") or os.path.expanduser("~/.cache/uavdepth/tensorrt")


def provider_options(providers: list[str], precision: str = "fp32", cache_dir: str | None = None) -> list[dict]:
    """ONNX Runtime provider options, one dict per provider: TensorRT's fp16 and engine/timing caches, CUDA's
    device and memory arena; CPU none."""
    out = []
    for p in providers:
        if p == "TensorrtExecutionProvider":
            cache = cache_dir or trt_cache_dir()
            out.append({
                "device_id": "0",
                "trt_fp16_enable": "True" if precision == "fp16" else "False",
                "trt_engine_cache_enable": "True", "trt_engine_cache_path": cache,
                "trt_timing_cache_enable": "True", "trt_timing_cache_path": cache,
                "trt_max_workspace_size": str(1 << 30),
            })  # fmt: skip
        elif p == "CUDAExecutionProvider":
            out.append({"device_id": "0", "arena_extend_strategy": "kSameAsRequested",
                        "cudnn_conv_algo_search": "HEURISTIC"})  # fmt: skip
        else:
            out.append({})
    return out


def gpu_providers_for(backend: str) -> list[str]:
    """The providers of a ``cuda`` / ``tensorrt`` backend, or one UserError saying what this build lacks."""
    import onnxruntime as ort

    have = ort.get_available_providers()
    wanted = GPU_BACKENDS[backend]
    if wanted[0] not in have:
        raise UserError(
            f"backend {backend}: this ONNX Runtime ({ort.__version__}) has no {wanted[0]} (it has "
            f"{', '.join(have)}) — install onnxruntime-gpu{' built with TensorRT' if backend == 'tensorrt' else ''} "
            "(on a Jetson, the JetPack onnxruntime wheel), or use --backend auto"
        )
    return [p for p in wanted if p in have]


def default_threads() -> int:
    return max(1, min(4, os.cpu_count() or 1))


class OrtBackend:
    """ONNX Runtime session over one file."""

    name = "onnxruntime"

    def __init__(self, path, threads: int | None = None, providers=None, precision: str = "fp32"):
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads or default_threads()
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.log_severity_level = 3
        self.providers = resolve_providers(providers)
        options = provider_options(self.providers, precision)
        if "TensorrtExecutionProvider" in self.providers:
            os.makedirs(
                options[self.providers.index("TensorrtExecutionProvider")]["trt_engine_cache_path"], exist_ok=True
            )
        try:
            self.session = ort.InferenceSession(str(path), opts, providers=self.providers, provider_options=options)
        except Exception as exc:  # ORT raises its own Fail/InvalidProtobuf/... types
            raise UserError(
                f"{path}: ONNX Runtime cannot load it ({_first_line(exc)}); re-export or re-import the model"
            ) from None
        self.input_name = self.session.get_inputs()[0].name
        self.device = self.session.get_providers()[0].replace("ExecutionProvider", "")
        self.precision = precision if self.device == "Tensorrt" else "fp32"

    @property
    def label(self) -> str:
        return f"onnxruntime:{self.device}"

    def run(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(self.session.run(None, {self.input_name: x})[0], dtype=np.float32)


class OpenVinoBackend:
    """OpenVINO compiled model(s) over one file, one per batch size."""

    name = "openvino"

    def __init__(self, path, threads: int | None = None, precision: str = "fp32", device: str = "CPU"):
        import openvino as ov

        self.core = ov.Core()
        try:
            self.model = self.core.read_model(str(path))
        except Exception as exc:
            raise UserError(
                f"{path}: OpenVINO cannot read it ({_first_line(exc)}); re-export or re-import the model"
            ) from None
        self.input_name = self.model.inputs[0].get_any_name()
        self.device, self.precision, self.threads = device, precision, threads or default_threads()
        self._compiled: dict[int, object] = {}
        self._queue = None  # the streams' AsyncInferQueue, made by the first batch
        self._shape = list(self.model.inputs[0].get_partial_shape())
        self._compile(1)

    @property
    def label(self) -> str:
        return f"openvino:{self.device}:{self.precision}"

    def _compiled_model(self, batch: int, streams: int):
        import openvino as ov

        model = self.model.clone()
        dims = [d.get_length() if d.is_static else -1 for d in self._shape]
        dims[0] = batch
        if any(d < 0 for d in dims):
            raise UserError("OpenVINO backend needs fixed input height and width in the ONNX file")
        model.reshape({self.input_name: ov.PartialShape(dims)})
        config = {
            "INFERENCE_PRECISION_HINT": "bf16" if self.precision == "bf16" else "f32",
            "PERFORMANCE_HINT": "LATENCY" if streams == 1 else "THROUGHPUT",
            "NUM_STREAMS": str(streams),
            "INFERENCE_NUM_THREADS": str(self.threads),
        }
        return self.core.compile_model(model, self.device, config)

    def _compile(self, batch: int):
        self._compiled[batch] = self._compiled_model(batch, streams=1).create_infer_request()
        return self._compiled[batch]

    def run(self, x: np.ndarray) -> np.ndarray:
        if x.shape[0] > 1 and self.threads > 1:
            return self._run_streams(x)
        req = self._compiled.get(x.shape[0]) or self._compile(x.shape[0])
        req.infer({0: np.ascontiguousarray(x)})
        return np.array(req.get_output_tensor(0).data, dtype=np.float32)

    def _run_streams(self, x: np.ndarray) -> np.ndarray:
        """A batch as one frame per request on ``threads`` single-thread streams; outputs in the input's order."""
        import openvino as ov

        if self._queue is None:
            self._queue = ov.AsyncInferQueue(self._compiled_model(1, streams=self.threads), self.threads)
        out: list = [None] * x.shape[0]

        def done(request, k):  # on OpenVINO's thread: the request is reused, so copy its output
            out[k] = np.array(request.get_output_tensor(0).data, dtype=np.float32)

        self._queue.set_callback(done)
        for k in range(x.shape[0]):
            self._queue.start_async({0: np.ascontiguousarray(x[k : k + 1])}, k)
        self._queue.wait_all()
        return np.concatenate(out)


def _first_line(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return (text[0] if text else type(exc).__name__)[:300]


def open_backend(path, backend: str = "auto", threads: int | None = None, precision: str = "auto", providers=None):
    """Open ``path`` on the chosen backend (see the module docstring for what ``auto`` picks)."""
    if backend not in BACKENDS:
        raise UserError(f"backend {backend!r}: choose one of {', '.join(BACKENDS)}")
    if precision not in PRECISIONS:
        raise UserError(f"precision {precision!r}: choose one of {', '.join(PRECISIONS)}")
    if backend == "auto":
        if providers or ort_gpu_providers():
            backend = "onnxruntime"
        elif openvino_installed() and platform.machine().lower() in ("x86_64", "amd64"):
            backend = "openvino"
        else:
            backend = "onnxruntime"
    if backend in GPU_BACKENDS:
        if precision == "bf16" or (precision == "fp16" and backend != "tensorrt"):
            raise UserError(f"precision {precision} with backend {backend}: fp16 engines are TensorRT's "
                            "(--backend tensorrt --precision fp16); CUDA runs the file's precision")  # fmt: skip
        return OrtBackend(path, threads, gpu_providers_for(backend), "fp16" if precision == "fp16" else "fp32")
    if precision == "fp16":
        raise UserError(
            "precision fp16 needs --backend tensorrt (or an fp16 ONNX file: `uavdepth models export --fp16`)"
        )
    if backend == "openvino":
        if not openvino_installed():
            raise UserError("backend openvino: the openvino package is not installed (pip install openvino)")
        if precision == "auto":
            precision = "bf16" if cpu_has_bf16() else "fp32"
        return OpenVinoBackend(path, threads, precision)
    if precision == "bf16":
        raise UserError(
            "precision bf16 needs --backend openvino (ONNX Runtime's CPU provider runs the file's precision)"
        )
    return OrtBackend(path, threads, providers)


def time_backend(backend, x: np.ndarray, seconds: float = 3.0, warmup: int = 3, min_runs: int = 10) -> list[float]:
    """Per-call latencies in ms of ``backend.run(x)`` for about ``seconds`` after ``warmup`` calls."""
    for _ in range(warmup):
        backend.run(x)
    times: list[float] = []
    start = time.perf_counter()
    while len(times) < min_runs or time.perf_counter() - start < seconds:
        t0 = time.perf_counter()
        backend.run(x)
        times.append((time.perf_counter() - t0) * 1e3)
    return times
