"""schemathesis against the service's own OpenAPI document: no 500, no answer off its schema."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

from tests.service.server import Server


def test_openapi_fuzzing_finds_no_server_error_or_schema_violation(tmp_path):
    # Plans that do get through stop after 0.3 s, so fuzzing stays quick. The fuzzer posts
    # batches faster than they plan; the 503 for too many at once has its own test
    # (test_integration), so here the limit is out of its way.
    srv = Server(tmp_path, workers=2, max_time_limit=0.3, max_running_batches=1000).start()
    try:
        st = shutil.which("st", path=str(Path(sys.executable).parent))
        assert st, "schemathesis is a dev dependency"
        proc = subprocess.run(
            [
                st,
                "run",
                srv.url + "/openapi.json",
                "--checks",
                "not_a_server_error,response_schema_conformance,status_code_conformance",
                "--max-examples",
                "25",
                "--seed",
                "1",
                "--request-timeout",
                "30",
                "--phases",
                "examples,fuzzing",
            ],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert proc.returncode == 0, proc.stdout[-4000:]
        # "Test cases: N generated, N passed" (a failure would add ", K failed").
        cases = re.search(r"(\d+) generated, (\d+) passed(.*)", proc.stdout)
        assert cases and int(cases.group(2)) >= 300 and "failed" not in cases.group(3), proc.stdout[-2000:]
    finally:
        srv.stop()
