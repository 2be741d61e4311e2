"""Shared fixtures: where the paper's real recordings are, free loopback ports, the MQTT broker address, a
private broker per test module, and the scripts of tools/ imported as modules."""
from __future__ import annotations

import importlib.util
import os
import socket
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("DRONELIGHT_SHARED", ROOT.parent / "shared"))
RECORDINGS = SHARED / "data" / "dronelight-glove" / "recordings"
STREAMS = SHARED / "data" / "dronelight-glove" / "streams"


@pytest.fixture(scope="session")
def recordings_dir() -> Path:
    if not RECORDINGS.is_dir():
        pytest.skip(f"the paper's recordings are not at {RECORDINGS}")
    return RECORDINGS


@pytest.fixture(scope="session")
def streams_dir() -> Path:
    if not STREAMS.is_dir():
        pytest.skip(f"the paper's streams are not at {STREAMS}")
    return STREAMS


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A free port on 127.0.0.1 (UDP by default)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def udp_port() -> int:
    return free_port(socket.SOCK_DGRAM)


@pytest.fixture
def tcp_port() -> int:
    return free_port(socket.SOCK_STREAM)


@pytest.fixture(scope="session")
def mqtt_broker() -> tuple[str, int]:
    """The mosquitto broker that .ci/run starts on 127.0.0.1 (DRONELIGHT_MQTT=host:port)."""
    addr = os.environ.get("DRONELIGHT_MQTT", "127.0.0.1:1883")
    host, port = addr.rsplit(":", 1)
    try:
        socket.create_connection((host, int(port)), timeout=1).close()
    except OSError:
        if os.environ.get("CI"):
            pytest.fail(f"no MQTT broker at {addr}; .ci/run should have started mosquitto")
        pytest.skip(f"no MQTT broker at {addr} (start mosquitto, or run .ci/run)")
    return host, int(port)


@pytest.fixture(scope="module")
def broker(tmp_path_factory):
    """A private mosquitto on 127.0.0.1 for one test module (`station_support.Broker`)."""
    from station_support import Broker

    b = Broker(tmp_path_factory.mktemp("mosquitto"))
    yield b
    b.stop()


def _load_tool(name: str):
    """tools/NAME.py imported as a module (tools/ is not a package), under a name of its own."""
    spec = importlib.util.spec_from_file_location(f"{name}_under_test", ROOT / "tools" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="session")
def load_tool():
    """`load_tool("bench_glove_stream")`: a script of tools/ as a module."""
    return _load_tool
