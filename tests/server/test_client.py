"""The client and the sharing commands against a real `moc serve` (SQLite and PostgreSQL)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import pytest

from moc.cli import main
from moc.client import (
    Client,
    OfflineQueue,
    RetryPolicy,
    ServerError,
    ServerUnavailableError,
    folder_manifest,
)
from moc.model import read_model, write_model
from moc.perception.detector import Detector
from moc.server.examples import example_model, object_view
from moc.server.local import free_port
from tests.server.conftest import ServerProcess, server_token

FAST_RETRY = RetryPolicy(attempts=3, backoff_s=0.05, max_backoff_s=0.1)


def test_push_pull_search_round_trip(server: ServerProcess, tmp_path: Path) -> None:
    token = server_token(server, "lab-a")
    model = example_model(1, name="red mug", tags=("kitchen",), attempts=2)
    folder = write_model(model, tmp_path / "mug")
    seen: list[tuple[str, int, int]] = []
    with Client(server.url, token=token, progress=lambda *a: seen.append(a)) as client:
        record = client.push(folder)
        assert record["model_id"] == model.metadata.id and record["version"] == 1
        assert seen[-1][0] == "upload" and seen[-1][1] == seen[-1][2] > 0
        again = client.push(folder)  # already there: nothing is sent
        assert again["model_id"] == model.metadata.id
        found = client.search("mug")["items"]
        assert [i["model_id"] for i in found] == [model.metadata.id]
        assert client.search("mug", has_experiences=False)["items"] == []
        pulled = client.pull(model.metadata.id, tmp_path / "pulled")
        assert read_model(pulled) == model
        by_object = client.pull(model.metadata.id, tmp_path / "by-object")
        assert read_model(by_object) == model
        with pytest.raises(Exception, match="already exists"):
            client.pull(model.metadata.id, tmp_path / "pulled")
        (tmp_path / "pulled" / "stale.txt").write_text("from before")
        replaced = client.pull(model.metadata.id, tmp_path / "pulled", overwrite=True)
        assert read_model(replaced) == model and not (replaced / "stale.txt").exists()
        # Neither the staging folder nor the old folder set aside is left behind.
        assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
        assert client.stats()["objects"] == 1


def test_a_commit_whose_answer_was_lost_is_recovered(server: ServerProcess, tmp_path: Path) -> None:
    """A retried commit finds its upload gone (the first try committed it): the client asks
    the server again and returns the stored record instead of failing the push."""
    token = server_token(server, "lab-a")
    model = example_model(2, name="lost answer")
    folder = write_model(model, tmp_path / "model")
    manifest = folder_manifest(folder)
    with Client(server.url, token=token, retry=FAST_RETRY) as client:
        opened = client.request(
            "POST", "/api/v1/uploads", json_body={"model_id": model.metadata.id, "files": manifest}
        ).json()
        for entry in opened["missing"]:
            client.request(
                "PUT",
                f"/api/v1/uploads/{opened['upload_id']}/blobs/{entry['sha256']}",
                body=(folder / entry["path"]).read_bytes(),
            )
        committed = client.request("POST", f"/api/v1/uploads/{opened['upload_id']}/commit").json()
        # The same commit again, as a retry after a lost answer would send it.
        with pytest.raises(ServerError) as refused:
            client.request("POST", f"/api/v1/uploads/{opened['upload_id']}/commit")
        assert refused.value.status == 404
        assert client._commit(opened["upload_id"], model.metadata.id, manifest) == committed
        # An upload that is gone for another reason (never committed) is still an error.
        other = example_model(3, name="never committed")
        other_folder = write_model(other, tmp_path / "other")
        with pytest.raises(ServerError, match="no upload"):
            client._commit("0" * 32, other.metadata.id, folder_manifest(other_folder))


def test_a_refusal_is_not_retried_and_names_the_problem(
    server: ServerProcess, tmp_path: Path
) -> None:
    folder = write_model(example_model(2), tmp_path / "m")
    started = time.monotonic()
    wrong = Client(server.url, token="moc_wrong", retry=RetryPolicy(attempts=5, backoff_s=1.0))
    with wrong, pytest.raises(ServerError, match="401: the API token is not valid") as caught:
        wrong.push(folder)
    assert caught.value.status == 401
    assert time.monotonic() - started < 1.0  # no backoff for a 4xx
    with Client(server.url) as anonymous, pytest.raises(ServerError, match="404"):
        anonymous.model("00000000-0000-4000-8000-000000000000")


def test_an_unreachable_server_is_retried_then_reported() -> None:
    url = f"http://127.0.0.1:{free_port()}"
    started = time.monotonic()
    client = Client(url, token="moc_x", retry=FAST_RETRY)
    with client, pytest.raises(ServerUnavailableError, match="failed 3 times; last: Connection"):
        client.stats()
    assert time.monotonic() - started >= 0.05 + 0.1 * 0.75  # it did wait between tries
    waits = list(
        RetryPolicy(attempts=6, backoff_s=0.5, max_backoff_s=3.0, jitter=0.0).waits_s(
            __import__("random").Random(0)
        )
    )
    assert waits == [0.5, 1.0, 2.0, 3.0, 3.0]


def test_large_files_go_in_chunks(server: ServerProcess, tmp_path: Path) -> None:
    token = server_token(server, "lab-a")
    model = example_model(3, views=3, view_px=96)
    folder = write_model(model, tmp_path / "m")
    with Client(server.url, token=token, chunk_bytes=4096) as client:
        client.push(folder)
        assert read_model(client.pull(model.metadata.id, tmp_path / "back")) == model


def test_offline_queue_drains_when_the_server_returns(
    tmp_path: Path, backend_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("MOC_QUEUE_DIR", str(tmp_path / "queue"))
    server = ServerProcess(tmp_path / "data", backend_url)
    folders = [write_model(example_model(10 + k), tmp_path / f"m{k}") for k in range(2)]
    server.start()
    token = server_token(server, "lab-a")
    server.stop()
    # The server is down: the push is queued (exit code 3), nothing is lost.
    down = ["--server", server.url, "--token", token, "--quiet", "--retries", "2"]
    assert main(["push", str(folders[0]), *down]) == 3
    assert main(["push", str(folders[1]), *down]) == 3
    queue = OfflineQueue(tmp_path / "queue")
    assert [e.folder for e in queue.entries()] == [f.resolve() for f in folders]
    server.start()
    try:
        assert main(["push", "--drain", "--server", server.url, "--token", token, "--json"]) == 0
        assert queue.entries() == []
        with Client(server.url) as client:
            assert client.stats()["objects"] == 2
    finally:
        server.stop()


def test_a_queued_model_the_server_refuses_is_set_aside(
    server: ServerProcess, tmp_path: Path
) -> None:
    token = server_token(server, "lab-a")
    folder = write_model(
        example_model(20, supersedes="00000000-0000-4000-8000-000000000000"), tmp_path / "orphan"
    )
    queue = OfflineQueue(tmp_path / "queue")
    queue.add(folder, server.url)
    with Client(server.url, token=token, retry=FAST_RETRY) as client:
        result = queue.drain(client)
    assert result.pushed == [] and result.remaining == 0
    assert "push the earlier version first" in result.failed[0]
    assert queue.entries() == []
    assert len(list((tmp_path / "queue" / "failed").glob("*.json"))) == 1


def test_cli_token_push_search_pull(
    server: ServerProcess, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    token = server_token(server, "lab-cli")
    assert token.startswith("moc_")
    detector = Detector()
    folders = [
        write_model(
            example_model(30 + k, name=f"cli object {k}", detector=detector), tmp_path / f"m{k}"
        )
        for k in range(3)
    ]
    capsys.readouterr()
    for folder in folders:
        assert main(["push", str(folder), "--server", server.url, "--token", token, "--json"]) == 0
    pushed = json.loads(capsys.readouterr().out.split("\n}\n")[0] + "\n}")
    assert pushed["url"].startswith(server.url + "/models/")

    assert main(["search", "cli", "--server", server.url, "--json"]) == 0
    items = json.loads(capsys.readouterr().out)
    assert sorted(i["name"] for i in items) == ["cli object 0", "cli object 1", "cli object 2"]

    photo = tmp_path / "photo.png"
    cv2.imwrite(str(photo), cv2.cvtColor(object_view(31, 70.0, noise=3.0), cv2.COLOR_RGB2BGR))
    assert main(["search", "--photo", str(photo), "--server", server.url, "--json"]) == 0
    ranked = json.loads(capsys.readouterr().out)
    assert ranked[0]["name"] == "cli object 1"

    model_id = items[0]["model_id"]
    assert main(["pull", model_id, "--server", server.url, "--out", str(tmp_path / "p")]) == 0
    assert read_model(tmp_path / "p").metadata.id == model_id

    assert main(["push", str(folders[0]), "--server", server.url]) == 2
    assert "no token: pass --token" in capsys.readouterr().err
    assert main(["search", "x", "--server", "ftp://nowhere"]) == 2
    assert "server URL must be http" in capsys.readouterr().err


def test_a_revoked_lab_can_no_longer_push(
    server: ServerProcess, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    token = server_token(server, "lab-gone")
    with Client(server.url, token=token) as client:
        client.push(write_model(example_model(40), tmp_path / "a"))
    revoke = ["token", "revoke", "--lab", "lab-gone", "--data", str(server.data_dir)]
    assert (
        main([*revoke, *(["--database", server.database_url] if server.database_url else [])]) == 0
    )
    assert "1 token(s) of lab lab-gone revoked" in capsys.readouterr().err
    later = write_model(example_model(41), tmp_path / "b")
    deadline = time.monotonic() + 15.0  # the server remembers a token for 5 s
    while True:
        with Client(server.url, token=token, retry=FAST_RETRY) as client:
            try:
                client.push(later)
            except ServerError as exc:
                assert exc.status == 401 and "revoked" in str(exc)
                break
        assert time.monotonic() < deadline, "a revoked token still writes after 15 s"
        time.sleep(1.0)
    assert main(["token", "revoke", "--lab", "nobody", "--data", str(server.data_dir)]) == 2
