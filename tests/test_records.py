import json

from phri_intent.records import provenance, write_record


def test_provenance_names_machine_command_and_versions():
    p = provenance(["bench/x.py", "--json", "out.json"])
    assert p["command"] == "bench/x.py --json out.json"
    assert p["machine"]["cores"] >= 1
    assert p["versions"]["numpy"]
    assert p["date"].endswith("+00:00")


def test_write_record_puts_the_header_first_and_replaces_an_old_one(tmp_path):
    f = tmp_path / "sub" / "rec.json"
    write_record(f, {"provenance": {"stale": 1}, "p50_ms": 1.5}, ["cmd"])
    d = json.loads(f.read_text())
    assert list(d) == ["provenance", "p50_ms"]
    assert "stale" not in d["provenance"] and d["provenance"]["command"] == "cmd"
    assert d["p50_ms"] == 1.5
    assert not list(f.parent.glob(".*tmp*"))
