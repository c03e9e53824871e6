"""Suite-wide settings.

``RIGPAPR_REQUIRE_INTEROP=1`` (set by .ci/run after it installs Chromium, the interop npm
packages and Blender) turns the skips of the browser/Babylon/Blender checks into failures, so a
broken CI setup cannot pass by skipping them."""

import os

import pytest

from rigpapr_io.process import tune_process

tune_process()  # as the command line does, so the suite's renders and fits run as a user's do

INTEROP_MODULES = ("test_view.py", "test_interop_babylon.py", "test_interop_blender.py")
# skips that are part of a test's design, not a missing tool
DESIGNED_SKIPS = ("one K is enough",)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if (
        report.skipped
        and os.environ.get("RIGPAPR_REQUIRE_INTEROP") == "1"
        and item.path.name in INTEROP_MODULES
    ):
        reason = (
            str(report.longrepr[-1]) if isinstance(report.longrepr, tuple) else str(report.longrepr)
        )
        if not any(s in reason for s in DESIGNED_SKIPS):
            report.outcome = "failed"
            report.longrepr = (
                f"RIGPAPR_REQUIRE_INTEROP=1 but this interop check was skipped: {reason}"
            )
