"""A real S3-compatible server for tests: moto's threaded server on a free loopback port, with one bucket.

``with s3_server(monkeypatch) as s3:`` starts it, points the standard AWS variables at it for the test
(``AWS_ENDPOINT_URL``, ``AWS_ACCESS_KEY_ID``/``AWS_SECRET_ACCESS_KEY`` = ``testing``, ``AWS_DEFAULT_REGION``),
creates ``s3.bucket`` and yields ``s3`` (``.endpoint``, ``.bucket``, ``.url(key)``); on exit the server's state
is reset and it stops.  ``tests/conftest.py`` exposes it as the ``s3_server`` fixture.
"""

from __future__ import annotations

import urllib.request
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from tests.helpers import free_tcp_port, wait_for


@dataclass(frozen=True)
class S3Server:
    endpoint: str  # http://127.0.0.1:PORT
    bucket: str

    def url(self, key: str = "") -> str:
        """``s3://BUCKET/KEY``."""
        return f"s3://{self.bucket}/{key.lstrip('/')}"


def _up(endpoint: str) -> bool:
    try:
        urllib.request.urlopen(endpoint + "/moto-api/", timeout=1).close()
        return True
    except OSError:
        return False


@contextmanager
def s3_server(monkeypatch, bucket: str | None = None) -> Iterator[S3Server]:
    """Start moto's server on 127.0.0.1 only, set the AWS variables through ``monkeypatch``, create a bucket."""
    import boto3
    from moto.server import ThreadedMotoServer

    port = free_tcp_port()
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    endpoint = f"http://127.0.0.1:{port}"
    try:
        wait_for(lambda: _up(endpoint), 20, f"moto's S3 server on {endpoint}")
        for name in ("AWS_PROFILE", "AWS_SESSION_TOKEN", "AWS_ENDPOINT_URL_S3", "UAVDEPTH_STORAGE_OPTIONS"):
            monkeypatch.delenv(name, raising=False)
        monkeypatch.setenv("AWS_ENDPOINT_URL", endpoint)
        monkeypatch.setenv("AWS_ACCESS_KEY_ID", "testing")
        monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", "testing")
        monkeypatch.setenv("AWS_DEFAULT_REGION", "us-east-1")
        monkeypatch.setenv("AWS_CONFIG_FILE", "/nonexistent/aws-config")  # no user profile leaks in
        monkeypatch.setenv("AWS_SHARED_CREDENTIALS_FILE", "/nonexistent/aws-credentials")
        s3 = S3Server(endpoint, bucket or f"uavdepth-test-{uuid.uuid4().hex[:12]}")
        boto3.client("s3", endpoint_url=endpoint, region_name="us-east-1").create_bucket(Bucket=s3.bucket)
        yield s3
    finally:
        try:  # moto's backends are process-wide: forget this test's buckets
            urllib.request.urlopen(urllib.request.Request(endpoint + "/moto-api/reset", method="POST"), timeout=5)
        except OSError:
            pass
        server.stop()
