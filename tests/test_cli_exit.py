"""The console script's way out (``artmuscle.cli.main``): the exit status, the output and the
exit handlers survive ending the process without the interpreter's teardown."""

import json
import os
import subprocess
import sys
import textwrap


def _main_with(tmp_path, argv, before=""):
    """Run ``main()`` in a new interpreter after ``before``; ``(returncode, stdout, stderr)``."""
    code = textwrap.dedent(f"""
        import atexit, sys, threading, time
        {before}
        atexit.register(lambda: open({str(tmp_path / "atexit.txt")!r}, "w").write("ran"))
        sys.argv = ["artmuscle", *{argv!r}]
        from artmuscle.cli import main
        main()
        """)
    env = {**os.environ, "ARTMUSCLE_COMPILE_CACHE": "0"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       timeout=300)
    return r.returncode, r.stdout, r.stderr


def test_success_keeps_the_json_document_and_runs_the_exit_handlers(tmp_path):
    rc, out, err = _main_with(tmp_path, ["info", "--json"])
    assert rc == 0, err
    assert json.loads(out)["robot"] == "thesis_arm_2dof"
    assert (tmp_path / "atexit.txt").read_text() == "ran"


def test_bad_input_keeps_exit_2_and_its_message(tmp_path):
    rc, out, err = _main_with(tmp_path, ["task", "no-such-task", "--json"])
    assert rc == 2
    assert out == ""
    assert "task must be one of" in err
    assert (tmp_path / "atexit.txt").read_text() == "ran"


def test_a_running_non_daemon_thread_is_waited_for(tmp_path):
    marker = tmp_path / "thread.txt"
    before = textwrap.indent(textwrap.dedent(f"""
        from artmuscle.cli import app
        def late_write() -> None:
            time.sleep(0.5)
            open({str(marker)!r}, "w").write("done")
        @app.command("leave-a-thread")
        def leave_a_thread() -> None:
            threading.Thread(target=late_write).start()
        """), "        ")
    rc, _out, err = _main_with(tmp_path, ["leave-a-thread"], before=before)
    assert rc == 0, err
    assert marker.read_text() == "done"


def test_an_uncaught_exception_keeps_its_traceback_and_exit_1(tmp_path):
    before = textwrap.indent(textwrap.dedent("""
        from artmuscle.cli import app
        @app.command("boom")
        def boom() -> None:
            raise RuntimeError("boom from the test")
        """), "        ")
    rc, _out, err = _main_with(tmp_path, ["boom"], before=before)
    assert rc == 1
    assert "Traceback" in err and "RuntimeError: boom from the test" in err
    assert (tmp_path / "atexit.txt").read_text() == "ran"
