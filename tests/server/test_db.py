"""The search planner, on SQLite and PostgreSQL (backend_url)."""

from __future__ import annotations

from moc.server.catalog import Catalog
from moc.server.db import make_engine
from moc.server.examples import example_model, model_files
from moc.server.ingest import UploadLimits, check_manifest, describe_model
from tests.server.conftest import manifest_of


def test_the_planner_gives_the_same_answers_whichever_index_drives(backend_url: str) -> None:
    catalog = Catalog(make_engine(backend_url))
    catalog.migrate()
    tokens = {lab: catalog.create_token(lab) for lab in ("big-lab", "small-lab")}
    labs = {lab: catalog.lab_for_token(t) for lab, t in tokens.items()}
    expected: dict[tuple[str, str], set[str]] = {}
    for k in range(40):
        lab = "small-lab" if k % 10 == 0 else "big-lab"
        words = "red mug" if k % 4 == 0 else ("red plate" if k % 4 == 1 else "blue bowl")
        if k == 7:
            words = "rare teapot"
        model = example_model(k, name=words, robot=f"robot-{k % 3}")
        files = model_files(model)
        info = describe_model(model, "1.2", sorted(files))
        manifest = check_manifest(
            manifest_of(files),
            UploadLimits(max_files=4096, max_blob_bytes=1 << 30, max_model_bytes=1 << 30),
        )
        lab_record = labs[lab]
        assert lab_record is not None
        catalog.commit(lab_record, None, info, manifest)
        for word in words.split():
            expected.setdefault((word, lab), set()).add(model.metadata.id)
            expected.setdefault((word, f"robot-{k % 3}"), set()).add(model.metadata.id)
    catalog.analyze()

    def ids(**kwargs: object) -> set[str]:
        return {i["model_id"] for i in catalog.search(limit=200, **kwargs)["items"]}  # type: ignore[arg-type]

    # Common word + rare lab, rare word + common lab, two words, word + robot.
    assert ids(query="red", lab="small-lab") == expected[("red", "small-lab")]
    assert ids(query="teapot", lab="big-lab") == expected[("teapot", "big-lab")]
    assert ids(query="red mug") == expected[("mug", "small-lab")] | expected[("mug", "big-lab")]
    assert ids(query="blue", robot="robot-1") == expected[("blue", "robot-1")]
    assert ids(lab="nobody") == set()
    # Paging through a lab-driven search visits every match once.
    seen: list[str] = []
    cursor = None
    while True:
        page = catalog.search(lab="big-lab", limit=7, cursor=cursor)
        seen += [i["model_id"] for i in page["items"]]
        cursor = page["next_cursor"]
        if cursor is None:
            break
    assert len(seen) == len(set(seen)) == 36
    catalog.engine.dispose()
