"""Resume records and the stage lock."""
import subprocess
import sys
import textwrap

import pytest

from pipeline import resume


def test_hash_changes_with_bytes_and_params(tmp_path):
    a = tmp_path / "a.xml"
    a.write_text("one")
    h1 = resume.hash_inputs([a], {"x": 1})
    assert h1 == resume.hash_inputs([a], {"x": 1})
    assert h1 != resume.hash_inputs([a], {"x": 2})
    a.write_text("two")
    assert h1 != resume.hash_inputs([a], {"x": 1})
    assert resume.hash_inputs([tmp_path / "missing"], {}) != resume.hash_inputs([a], {})


def test_done_requires_same_hash_and_existing_verified_outputs(tmp_path):
    log = resume.ResumeLog(tmp_path, "extract")
    (tmp_path / "s.h5").write_text("x")
    log.mark_done("set01/video_0001", "h", ["s.h5"])
    assert log.is_done("set01/video_0001", "h")
    assert not log.is_done("set01/video_0001", "other")

    def reject(path):
        raise ValueError("corrupt")

    assert not log.is_done("set01/video_0001", "h", verify=reject)
    (tmp_path / "s.h5").unlink()
    assert not log.is_done("set01/video_0001", "h")
    log.mark_failed("set01/video_0001", "h", "boom")
    assert log.get("set01/video_0001").status == "failed"
    assert [r.unit for r in log.records()] == ["set01/video_0001"]


def test_unreadable_record_counts_as_missing(tmp_path):
    log = resume.ResumeLog(tmp_path, "flow")
    log.mark_done("c", "h", [])
    next(log.dir.glob("*.json")).write_text("{truncated")
    assert log.get("c") is None and not log.is_done("c", "h")


def test_second_run_on_same_folder_stops_with_clear_message(tmp_path):
    holder = textwrap.dedent(f"""
        import sys, time
        from pipeline import resume
        with resume.stage_lock({str(tmp_path)!r}, "extract"):
            print("locked", flush=True)
            sys.stdin.readline()
    """)
    p = subprocess.Popen([sys.executable, "-c", holder], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "locked"
        with pytest.raises(resume.StageBusy, match=f"pid {p.pid}"):
            with resume.stage_lock(tmp_path, "extract"):
                pass
        with resume.stage_lock(tmp_path, "flow"):  # another stage is not blocked
            pass
    finally:
        p.communicate("\n", timeout=10)
    with resume.stage_lock(tmp_path, "extract"):  # released once the holder is gone
        pass
