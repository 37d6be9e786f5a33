"""Perception test fixtures: a per-session model cache and user-model folder, so tests never touch ~/.cache."""

import os

import pytest

SMALL = (192, 64)  # the test input size: divisible by 32 (ResNet) and 16 (Lite-Mono), fast on 2 cores


@pytest.fixture(scope="session", autouse=True)
def model_dirs(tmp_path_factory):
    cache = tmp_path_factory.mktemp("model-cache")
    users = tmp_path_factory.mktemp("user-models")
    old = {k: os.environ.get(k) for k in ("UAVDEPTH_MODEL_CACHE", "UAVDEPTH_MODELS")}
    os.environ["UAVDEPTH_MODEL_CACHE"], os.environ["UAVDEPTH_MODELS"] = str(cache), str(users)
    yield {"cache": cache, "users": users}
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
