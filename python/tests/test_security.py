"""The client and the worker against a coordinator with TLS and role tokens made by
``deploy/gen-secrets.sh``: the CA file and tokens work, a missing or wrong-role token is
a :class:`flapfarm.FlapfarmError` with the coordinator's status."""

from __future__ import annotations

import shutil
import subprocess
import threading
from pathlib import Path
from typing import Iterator

import grpc
import pytest

import flapfarm
from conftest import zdt1_config
from farm import REPO, Coordinator


@pytest.fixture(scope="module")
def secrets(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if shutil.which("openssl") is None:
        pytest.skip("deploy/gen-secrets.sh needs openssl")
    d = tmp_path_factory.mktemp("secrets")
    subprocess.run([str(REPO / "deploy" / "gen-secrets.sh"), str(d), "localhost", "127.0.0.1"],
                   check=True, capture_output=True)
    return d


@pytest.fixture(scope="module")
def secured(secrets: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Coordinator]:
    config = tmp_path_factory.mktemp("config") / "coordinator.toml"
    config.write_text(
        "[security]\n"
        f'tls_cert = "{secrets / "server.crt"}"\n'
        f'tls_key = "{secrets / "server.key"}"\n'
        f'tokens_file = "{secrets / "tokens.toml"}"\n'
    )
    db = tmp_path_factory.mktemp("store") / "flapfarm.db"
    with Coordinator(db, ["--config", str(config)]) as c:
        yield c


def https(c: Coordinator) -> str:
    return f"https://localhost:{c.addr.rsplit(':', 1)[1]}"


def test_tokens_and_tls_from_gen_secrets(secured: Coordinator, secrets: Path) -> None:
    ca = secrets / "ca.crt"
    submitter = flapfarm.Client(https(secured), token_file=secrets / "submitter.token", tls_ca=ca)
    campaign = submitter.submit(zdt1_config("secured", population=8, generations=2))
    worker = flapfarm.Worker(problem="nothing-here", evaluate=lambda x: [0.0])
    # A worker token serves; the built-in campaign is not its problem, so it waits.
    thread = threading.Thread(
        target=worker.run, args=(https(secured),),
        kwargs={"token_file": secrets / "worker.token", "tls_ca": ca}, daemon=True)
    thread.start()
    reader = flapfarm.Client(https(secured), token=(secrets / "reader.token").read_text(), tls_ca=ca)
    assert campaign.id in [c.campaign_id for c in reader.campaigns()]
    with pytest.raises(flapfarm.FlapfarmError) as err:
        reader.submit(zdt1_config("not-allowed"))
    assert err.value.code is grpc.StatusCode.PERMISSION_DENIED
    assert submitter.campaign(campaign.id).cancel().status is flapfarm.Status.CANCELLED
    worker.stop()
    thread.join(30)
    assert not thread.is_alive()


def test_no_token_is_unauthenticated(secured: Coordinator, secrets: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("FLAPFARM_TOKEN", raising=False)
    with flapfarm.Client(https(secured), tls_ca=secrets / "ca.crt") as c:
        with pytest.raises(flapfarm.FlapfarmError) as err:
            c.campaigns()
    assert err.value.code is grpc.StatusCode.UNAUTHENTICATED and "bearer token" in err.value.message


def test_an_untrusted_server_is_unavailable(secured: Coordinator, secrets: Path) -> None:
    # The system roots do not trust the farm's private CA.
    with flapfarm.Client(https(secured), token_file=secrets / "reader.token", timeout_s=5) as c:
        with pytest.raises(flapfarm.FlapfarmError) as err:
            c.campaigns()
    assert err.value.code is grpc.StatusCode.UNAVAILABLE


def test_token_from_the_environment(secured: Coordinator, secrets: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FLAPFARM_TOKEN", (secrets / "reader.token").read_text())
    with flapfarm.Client(https(secured), tls_ca=secrets / "ca.crt") as c:
        assert isinstance(c.campaigns(), list)
