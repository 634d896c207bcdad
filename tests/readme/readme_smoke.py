"""The README smoke test: every fenced ```bash block of README.md runs, in a
fresh folder where `build` is this build tree and `data/motorcycle` the test
scene, and must exit 0. A block right after the line `<!-- smoke: skip -->`
is left out: the setup commands themselves (scripts/run-demo.sh and
scripts/run-tests.sh, which CI runs anyway). ```python blocks run with
python3, the package from this build (PYTHONPATH).

    readme_smoke.py README BUILD_DIR SCENE_DIR WORK_DIR"""
import os
import re
import shutil
import subprocess
import sys
import time

SKIP = "<!-- smoke: skip -->"


def blocks(text):
    """(language, code, skipped) of each fenced block, in order."""
    out = []
    for m in re.finditer(r"^```(\w*)\n(.*?)^```", text, re.M | re.S):
        before = text[: m.start()].rstrip("\n").splitlines()
        skipped = bool(before) and before[-1].strip() == SKIP
        out.append((m.group(1), m.group(2), skipped))
    return out


def main():
    readme, build, scene, work = sys.argv[1:5]
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(os.path.join(work, "data"))
    os.symlink(os.path.abspath(build), os.path.join(work, "build"))
    os.symlink(os.path.abspath(scene), os.path.join(work, "data", "motorcycle"))
    env = dict(os.environ, PYTHONPATH=os.path.join(os.path.abspath(build), "python"))
    ran = failed = skipped = 0
    for lang, code, skip in blocks(open(readme).read()):
        if lang not in ("bash", "sh", "python"):
            continue
        if skip:
            skipped += 1
            continue
        cmd = ["python3", "-c", code] if lang == "python" else ["bash", "-euo", "pipefail", "-c", code]
        t = time.time()
        p = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, timeout=600)
        ran += 1
        first = code.strip().splitlines()[0]
        if p.returncode != 0:
            failed += 1
            print(f"FAIL ({p.returncode}) {lang} block: {first}\n{p.stdout[-2000:]}{p.stderr[-2000:]}")
        else:
            print(f"ok   {time.time() - t:5.1f} s  {first}")
    print(f"readme_smoke: {ran} blocks run, {skipped} skipped (setup), {failed} failed")
    if ran == 0:
        print("readme_smoke: the README has no ```bash or ```python block")
        return 1
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
