"""policy_source: the fingerprint an evaluation folder's records are checked against."""

from manidp.eval.policy_eval import policy_source


def test_fingerprint_follows_the_files(tmp_path):
    folder = tmp_path / "policy"
    folder.mkdir()
    (folder / "config.json").write_text("{}")
    (folder / ".hidden.tmp").write_text("ignored")
    profile = tmp_path / "profile.json"
    profile.write_text("{}")
    first = policy_source(folder, profile, "on")
    assert first == policy_source(folder, profile, "on")
    assert first["guidance"] == "on" and first["profile_sha256"] is not None
    assert policy_source(folder)["profile_sha256"] is None
    (folder / ".hidden.tmp").write_text("changed")  # hidden temporaries do not count
    assert policy_source(folder, profile, "on") == first
    (folder / "config.json").write_text('{"a": 1}')
    assert policy_source(folder, profile, "on")["policy_files_sha256"] != first["policy_files_sha256"]
