"""Where the shipped sounds and models are found: the override, then the package, then the checkout."""

import pytest

from walkaid import resources


def test_an_override_wins_and_a_relative_models_path_finds_the_shipped_file(tmp_path, monkeypatch):
    site, work = tmp_path / "site-models", tmp_path / "work"
    site.mkdir(), work.mkdir()
    (site / "mine.pt").write_bytes(b"a site's own model")
    monkeypatch.setenv("WALKAID_MODELS_DIR", str(site))
    monkeypatch.chdir(work)  # no models/ folder in the working folder
    assert resources.shipped_dir("models") == site
    assert resources.find_shipped_file("models/mine.pt") == site / "mine.pt"
    assert str(resources.find_shipped_file("models/none.pt")) == "models/none.pt"  # found nowhere: as given


def test_a_model_missing_because_the_override_moved_the_search_says_so(tmp_path, monkeypatch, capsys):
    """Found by a README walk-through: with WALKAID_MODELS_DIR set, replay said only "models/gonet-t.fp32.pt: no
    such model file", not that the variable had sent the search away from the shipped model."""
    from walkaid.cli import main

    site, work = tmp_path / "site-models", tmp_path / "work"
    site.mkdir(), work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.delenv("WALKAID_MODELS_DIR", raising=False)
    assert resources.override_note("models/gonet-t.fp32.pt") == ""
    monkeypatch.setenv("WALKAID_MODELS_DIR", str(site))
    note = f" ($WALKAID_MODELS_DIR is set: the shipped models are looked for in {site}, not those walkaid ships)"
    assert resources.override_note("models/gonet-t.fp32.pt") == note
    assert resources.override_note(tmp_path / "models" / "x.pt") == resources.override_note("mine.pt") == ""
    from walkaid.errors import UserError
    from walkaid.modelfile import read_metadata

    with pytest.raises(UserError, match=r"^models/gonet-t.fp32.pt: no such model file \(make one with `walkaid export`\) "
                                        r"\(\$WALKAID_MODELS_DIR is set"):
        read_metadata("models/gonet-t.fp32.pt")
    (work / "bad.yaml").write_text("model:\n  path: models/gonet-t.fp32.pt\n")
    assert main(["config", "check", str(work / "bad.yaml")]) == 2
    assert note.strip(" ()") in capsys.readouterr().err


def test_a_file_in_the_working_folder_is_used_as_given(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "gonet-t.fp32.pt").write_bytes(b"here")
    assert str(resources.find_shipped_file("models/gonet-t.fp32.pt")) == "models/gonet-t.fp32.pt"


def test_the_package_copy_comes_before_the_checkout(tmp_path, monkeypatch):
    package = tmp_path / "site" / "walkaid"
    (package / "_shipped" / "sounds").mkdir(parents=True)
    (tmp_path / "site" / "sounds").mkdir()
    monkeypatch.delenv("WALKAID_SOUNDS_DIR", raising=False)
    monkeypatch.setattr(resources, "PACKAGE_DIR", package)
    assert resources.shipped_dir("sounds") == package / "_shipped" / "sounds"
    (package / "_shipped" / "sounds").rmdir()
    assert resources.shipped_dir("sounds") == tmp_path / "site" / "sounds"  # a checkout: beside the package
    with pytest.raises(ValueError, match="the shipped folders are sounds, models"):
        resources.shipped_dir("weights")
