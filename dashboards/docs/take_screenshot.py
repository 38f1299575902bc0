#!/usr/bin/env python3
"""Screenshots a running `prehend-dash live` page with headless Chromium.

    python3 dashboards/docs/take_screenshot.py http://127.0.0.1:8050/ dashboards/docs/screenshot.png [wait_s]
"""
import shutil
import sys
import tempfile
import time

from selenium import webdriver
from selenium.webdriver.chrome.service import Service

url, out = sys.argv[1], sys.argv[2]
wait = float(sys.argv[3]) if len(sys.argv) > 3 else 4.0
profile = tempfile.mkdtemp(prefix="prehend-shot-")
opts = webdriver.ChromeOptions()
opts.binary_location = shutil.which("chromium")
for a in ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
          "--disable-background-networking", "--disable-component-update", "--disable-sync",
          "--disable-dev-shm-usage", f"--user-data-dir={profile}", "--window-size=1400,1200",
          "--hide-scrollbars"]:
    opts.add_argument(a)
d = webdriver.Chrome(service=Service(executable_path=shutil.which("chromedriver")), options=opts)
try:
    d.get(url)
    time.sleep(wait)
    d.save_screenshot(out)
finally:
    d.quit()
    shutil.rmtree(profile, ignore_errors=True)
print(out)
