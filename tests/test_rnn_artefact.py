"""Generic versioned JSON artefacts (fmu_controller.artefact)."""
import json

import numpy as np
import pytest

from fmu_controller.artefact import (HASH_KEY, content_sha256, jsonable, load_artefact, make_artefact, provenance,
                                     write_artefact)
from fmu_controller.errors import InputError


def _doc():
    body = {"matrix": np.arange(6.0).reshape(2, 3) / 7, "x": np.float64(0.1 + 0.2), "flag": np.bool_(True),
            "missing": float("nan")}
    return make_artefact("rnnmpc.test", 2, body, provenance({"a": 1}, {"data.csv": "0" * 64}))


def test_round_trip_keeps_hash(tmp_path):
    doc = _doc()
    assert doc["missing"] is None and doc["flag"] is True
    p = write_artefact(tmp_path / "a.json", doc)
    back = load_artefact(p, "rnnmpc.test", (1, 2))
    assert back == doc and back[HASH_KEY] == content_sha256(back)
    assert back["matrix"][1][2] == 5.0 / 7  # floats round-trip exactly
    assert set(back["provenance"]) >= {"config", "inputs", "packages", "python", "git"}


def test_same_content_same_bytes(tmp_path):
    a = write_artefact(tmp_path / "a.json", _doc()).read_bytes()
    b = write_artefact(tmp_path / "b.json", _doc()).read_bytes()
    assert a == b


def test_checks(tmp_path):
    doc = _doc()
    p = write_artefact(tmp_path / "a.json", doc)
    with pytest.raises(InputError, match="schema_version 2 not supported"):
        load_artefact(p, "rnnmpc.test", (1,))
    with pytest.raises(InputError, match="schema is"):
        load_artefact(p, "rnnmpc.other", (2,))
    d = json.loads(p.read_text())
    d["x"] = 1.0
    p.write_text(json.dumps(d))
    with pytest.raises(InputError, match="mismatch"):
        load_artefact(p, "rnnmpc.test", (2,))
    p.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_artefact(p, "rnnmpc.test", (2,))

    def validate(d):
        raise InputError("matrix: wrong shape")

    write_artefact(p, doc)
    with pytest.raises(InputError, match=r"a\.json: matrix: wrong shape"):
        load_artefact(p, "rnnmpc.test", (2,), validate)
    doc2 = dict(doc)
    doc2["x"] = 3.0
    with pytest.raises(ValueError):
        write_artefact(tmp_path / "c.json", doc2)
    assert not (tmp_path / "c.json").exists()
    with pytest.raises(ValueError, match="reserved"):
        make_artefact("s", 1, {"schema": 1}, {})


def test_jsonable_rejects_objects():
    assert jsonable({"a": (1, np.int64(2))}) == {"a": [1, 2]}
    with pytest.raises(TypeError):
        jsonable({"a": object()})
