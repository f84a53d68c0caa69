#!/usr/bin/env python3
"""Installs ONNX Runtime's shared library from the pinned PyPI wheel into a local folder.

ort's own binary download cannot work on the robots' networks (nor here); the PyPI wheel
`onnxruntime==VERSION` carries `onnxruntime/capi/libonnxruntime.so.VERSION`, which `ort`
loads at run time (`load-dynamic`). pip picks the wheel for this machine's architecture
(x86_64 or aarch64). Idempotent: does nothing when the library is already there.
"""

import argparse
import glob
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--version", required=True)
    ap.add_argument("--out", required=True, help="folder; the library goes to OUT/lib/")
    args = ap.parse_args()
    lib_name = f"libonnxruntime.so.{args.version}"
    lib_dir = os.path.join(args.out, "lib")
    target = os.path.join(lib_dir, lib_name)
    if os.path.exists(target):
        return 0
    os.makedirs(lib_dir, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--only-binary=:all:",
               "--disable-pip-version-check", "-q", "-d", tmp, f"onnxruntime=={args.version}"]
        print("+", " ".join(cmd), flush=True)
        r = subprocess.run(cmd)
        if r.returncode != 0:
            print(f"error: pip could not download onnxruntime=={args.version}", file=sys.stderr)
            return 2
        wheels = glob.glob(os.path.join(tmp, "onnxruntime-*.whl"))
        if len(wheels) != 1:
            print(f"error: expected one onnxruntime wheel in {tmp}, found {wheels}", file=sys.stderr)
            return 2
        member = f"onnxruntime/capi/{lib_name}"
        with zipfile.ZipFile(wheels[0]) as z:
            if member not in z.namelist():
                print(f"error: {wheels[0]} has no {member}", file=sys.stderr)
                return 2
            partial = target + ".partial"
            with z.open(member) as src, open(partial, "wb") as dst:
                shutil.copyfileobj(src, dst)
            os.replace(partial, target)
        link = os.path.join(lib_dir, "libonnxruntime.so")
        if os.path.lexists(link):
            os.remove(link)
        os.symlink(lib_name, link)
    print(f"installed {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
