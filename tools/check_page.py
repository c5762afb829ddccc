"""Open a `simdata view` page in headless Chromium and check it as a person would.

Every <video> must load and play (its time advances) and every <img> must decode. Prints one
line per video and exits 1 if anything fails; with --screenshot, saves the page as a PNG.

    python tools/check_page.py data/cl/view/index.html \
        --screenshot docs/dataset_page.png --scroll "h2 >> nth=1"

Needs Playwright (the [browser] extra) and a Chromium (`make browser-deps` installs Debian's);
Playwright drives that executable, so no browser is downloaded.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from playwright.sync_api import sync_playwright

# Plays each video for a moment and reports what the browser saw.
PROBE = """async (ms) => {
  const videos = [...document.querySelectorAll('video')];
  const results = [];
  for (const v of videos) {
    v.muted = true;
    let error = null;
    try {
      await v.play();
      await new Promise(r => setTimeout(r, ms));
      v.pause();
    } catch (e) { error = String(e); }
    results.push({src: v.getAttribute('src'), time: v.currentTime, ready: v.readyState,
                  width: v.videoWidth, height: v.videoHeight,
                  error: error || (v.error ? 'media error ' + v.error.code : null)});
  }
  const images = [...document.querySelectorAll('img')];
  const broken = images.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.alt);
  return {videos: results, images: images.length, broken};
}"""


def find_chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if path := shutil.which(name):
            return path
    raise SystemExit("no Chromium found: run `make browser-deps` (Debian: apt-get install chromium)")


def check_page(
    page: Path, *, screenshot: Path | None = None, scroll: str | None = None, play_ms: int = 600
) -> dict:
    """What the browser saw on `page`: per video its time after playing, size and error."""
    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=find_chromium(), args=["--autoplay-policy=no-user-gesture-required"]
        )
        try:
            tab = browser.new_page(viewport={"width": 1400, "height": 900})
            tab.goto(page.resolve().as_uri(), wait_until="load")
            seen = tab.evaluate(PROBE, play_ms)
            if screenshot is not None:  # the page as it shows, videos playing
                tab.evaluate("async () => { for (const v of document.querySelectorAll('video')) v.play(); }")
                tab.wait_for_timeout(1500)
                if scroll:
                    tab.locator(scroll).first.evaluate("e => e.scrollIntoView()")
                else:
                    tab.evaluate("() => window.scrollTo(0, 0)")
                screenshot.parent.mkdir(parents=True, exist_ok=True)
                tab.screenshot(path=str(screenshot), full_page=False)
        finally:
            browser.close()
    seen["ok"] = (
        bool(seen["videos"])
        and all(v["error"] is None and v["time"] > 0 and v["width"] > 0 for v in seen["videos"])
        and not seen["broken"]
    )
    return seen


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("page", type=Path, help="an index.html written by `simdata view`")
    parser.add_argument("--screenshot", type=Path, metavar="FILE.png", help="save the page's first screen")
    parser.add_argument(
        "--scroll", metavar="SELECTOR", help="scroll this element to the top before the screenshot (e.g. h2)"
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args()
    if not args.page.is_file():
        raise SystemExit(f"{args.page} does not exist; run `simdata view DIR` first")
    seen = check_page(args.page, screenshot=args.screenshot, scroll=args.scroll)
    if args.json:
        print(json.dumps(seen))
    else:
        for v in seen["videos"]:
            state = "plays" if v["error"] is None and v["time"] > 0 else f"FAILS ({v['error']})"
            print(f"{v['src']}: {state}, {v['width']}x{v['height']}, t={v['time']:.2f} s")
        print(f"{seen['images']} images, {len(seen['broken'])} broken; {'ok' if seen['ok'] else 'FAILED'}")
    return 0 if seen["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
