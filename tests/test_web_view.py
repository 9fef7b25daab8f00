"""The web viewer on a recorded run, in a headless browser (skipped where none can be had: deploy/webcheck.py)."""

import os
import signal
import subprocess
import sys

import numpy as np
import pytest
import yaml

from deploy import webcheck
from deploy.viewer import wait_for_port, web_url, grpc_url
from plumbing.runtime import free_port
from plumbing.telemetry import Telemetry
from tests.conftest import ROOT

pytestmark = [pytest.mark.slow, pytest.mark.timeout(180),
              pytest.mark.skipif(webcheck.available() is not None, reason=str(webcheck.available()))]


def _record(run_dir):
    rng = np.random.default_rng(0)
    learner = Telemetry("webview", "learner", "learner", "save", run_dir, blueprint="file")
    spectral = Telemetry("webview", "spectral", "spectral", "save", run_dir)
    for u in range(40):
        learner.scalars({"mi": 0.01 * u, "usage0": 0.5, "usage1": 0.5, "dropped_stale": u // 10}, update=u,
                        env_steps=4096 * u)
        if u % 10 == 0:
            learner.scalars({"success_rate": u / 40, "ratio_to_optimal": 1 + 20 / (u + 1)}, update=u)
            learner.image("images/option_map", rng.integers(0, 255, (8, 35, 3), dtype=np.uint8), update=u)
            spectral.image("images/eigenfunctions", rng.integers(0, 255, (17, 26, 3), dtype=np.uint8), iteration=u)
    learner.close()
    spectral.close()


def test_the_web_viewer_renders_a_recorded_run(tmp_path):
    run_dir = tmp_path / "runs" / "webview"
    _record(run_dir)
    grpc, web = free_port(), free_port()
    deploy_file = tmp_path / "pc.yaml"
    deploy_file.write_text(yaml.safe_dump({"processes": {"viewer": {
        "command": f"rerun --serve-web --bind 127.0.0.1 --port {grpc} --web-viewer-port {web}", "disabled": True}}}))
    viewer = subprocess.Popen([sys.executable, "-m", "deploy", "view", str(run_dir), "--web", "-f", str(deploy_file)],
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                              start_new_session=True)
    try:
        assert wait_for_port(web, 60), "the web viewer did not come up"
        result = webcheck.check(web_url(web, grpc_url(grpc)), tmp_path / "shot.png", wait_s=25)
    finally:
        os.killpg(viewer.pid, signal.SIGTERM)
        viewer.wait(20)
    assert result["errors"] == [], result["errors"][:3]
    from PIL import Image

    shot = np.asarray(Image.open(result["screenshots"][0]).convert("RGB"))
    assert shot.shape[:2] == (webcheck.VIEWPORT["height"], webcheck.VIEWPORT["width"])
    assert shot.std() > 10 and len(np.unique(shot.reshape(-1, 3), axis=0)) > 200  # drawn, not blank
