"""Fetch the Panda gripper and arm MuJoCo models reproducibly (stdlib + pip only).

robosuite's wheel (MIT) ships the Franka Panda hand (``grippers/panda_gripper.xml``, which
compiles alone as a floating gripper) and the Panda arm (``robots/panda/robot.xml``) with their
meshes (DESIGN §10). robosuite itself is not installed: its requirements pin mink 0.0.5 and
opencv-python, which conflict with the project's lock. This script

1. downloads that exact wheel with pip (``pip download --no-deps --only-binary=:all:``, a pure
   ``py3-none-any`` wheel, 157 MB) into a temporary folder, or takes a wheel already on disk
   (``--wheel``),
2. checks the wheel's size and sha256 against ``WHEEL_SIZE`` / ``WHEEL_SHA256`` and that its
   licence file is the MIT licence,
3. extracts the two MJCF files and every file they reference (``FILES``, paths relative to
   ``robosuite/models/assets/`` so the XMLs' relative mesh paths resolve), plus the licence
   and authors files, checking each against its pinned sha256,
4. writes ``SOURCE`` (where the files come from) and ``MANIFEST.sha256`` (``sha256sum -c``
   format, sorted, every installed file) and installs the folder atomically (built beside the
   destination, then renamed) at ``<repo>/.cache/models/robosuite`` (or ``--dest``).

Idempotent: when the destination's manifest is the expected one and every file in it has its
checksum, nothing is downloaded. Nothing is fetched at run time; the simulator only reads
this folder.

    .tools/bin/python scripts/fetch_robot_models.py          # what `make models` runs
    python3 scripts/fetch_robot_models.py --wheel ~/robosuite-1.5.2-py3-none-any.whl
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

ROBOSUITE_VERSION = "1.5.2"
WHEEL_NAME = f"robosuite-{ROBOSUITE_VERSION}-py3-none-any.whl"
WHEEL_SHA256 = "b9e02df55de8949739de6ba1d196d2ba59cf33c51a76efcfbe5c2f73cdcf99ce"
WHEEL_SIZE = 156_827_641
ASSETS = "robosuite/models/assets/"
# installed path (= member of the wheel below ASSETS) -> sha256: the two MJCF files and every
# file their ``file="..."`` attributes name (the gripper's 5 STL meshes, the arm's 8 STL
# collision meshes and 50 OBJ visual meshes; robosuite's unused .dae/.obj gripper meshes are left out)
FILES = {
    "grippers/panda_gripper.xml": "066fd7ae45afb11e1844869360e587646e9768210ba5389aa3cd35292cde29c1",
    "grippers/meshes/panda_gripper/hand.stl": "94493e94f30fe940f2c8ca2f155c3bbe67bbff406d3edf5e261670d2f0f6e2ed",
    "grippers/meshes/panda_gripper/hand_vis.stl": "fdeb1a924b8d0f1f997f47d6d8af102c7290a1d5144145efdc39501dc13f0fa1",
    "grippers/meshes/panda_gripper/finger.stl": "2d07a740392f3b9b0816f65d64fff9927d3d57c897870fc4b6ff9c56fff3a0c8",
    "grippers/meshes/panda_gripper/finger_vis.stl": "e49613148a74f1ba9b5793813078e5becf15833e0296073dc1c523508be35ae4",
    "grippers/meshes/panda_gripper/finger_longer.stl": "8857e33ee59c3a395c3036a11e4f1731c88c203c821bb03ca97737a2d04cba27",
    "robots/panda/robot.xml": "67f62e98681d2ae0d5c50352105492b0041bcc9b9502e83fed02823195338c90",
    "robots/panda/meshes/link0.stl": "dfc6d94330de8ddb005b311bfdba9f3b8e1aa7c256b71592ee7ff32cb9a9a5aa",
    "robots/panda/meshes/link1.stl": "d24e332dffccf260b91d05dde17c5998bb9559d37da8608a8ee5213d9661f603",
    "robots/panda/meshes/link2.stl": "370f7605a0fae3529db169ded50f52f171024aa792d4d773bc84197301f6a039",
    "robots/panda/meshes/link3.stl": "0a8d638b9349c6c0eefc4e888636ac4838c4b27170f18a51699321118af709c1",
    "robots/panda/meshes/link4.stl": "0180ebb5772ec9840cb049750cffb29a9ddc90311752a16ea34757782ef9e48d",
    "robots/panda/meshes/link5.stl": "dd17e688c7870e722283525879643d53a74c0024d328b0e14b034b54c8b6c31a",
    "robots/panda/meshes/link6.stl": "20b768e99a0e0440b5754dcca108016434e57937cc356acd9c352ccd3cb27f77",
    "robots/panda/meshes/link7.stl": "92ac6afcf7574c034d3170d8a68e95ac9048ab9d0dd5bbd8311b86e551b9ab1c",
    "robots/panda/obj_meshes/link0_vis/link0_vis_0.obj": "ff032aa0aa3514c0820f8c07a676892fe5a7a85977ed3e4818d8ee8080cd8a2c",
    "robots/panda/obj_meshes/link0_vis/link0_vis_1.obj": "d033464e59f40a3096d2d6cf7853afb5bdb258bf19accefa24fa040ea73763e2",
    "robots/panda/obj_meshes/link0_vis/link0_vis_2.obj": "5f8782b8a222da3981d0c0108930fb8dadf44639a16bd85bc89cd7401ee5a766",
    "robots/panda/obj_meshes/link0_vis/link0_vis_3.obj": "3fc91c0cd10c4aef9a493699fa83457c225d0854b28d55ccb0b47fe38f412f28",
    "robots/panda/obj_meshes/link0_vis/link0_vis_4.obj": "f23819a788f7ce26965e540cef7a9bf5970ed99da3c1b875a91b0e544511e39d",
    "robots/panda/obj_meshes/link0_vis/link0_vis_5.obj": "e8e5ff98258aaca852979fd62a39d929c1d726d9e6fa19f1acc030553cdf2ed3",
    "robots/panda/obj_meshes/link0_vis/link0_vis_6.obj": "41be78cbdc6b0d401efe4fa630fe6924ee3312e294403aa35a4e18a70f99139e",
    "robots/panda/obj_meshes/link0_vis/link0_vis_7.obj": "75e3a2661f6366bb6c665282cd77f18b0da09ec1eaa8df29617fccf279970f6f",
    "robots/panda/obj_meshes/link0_vis/link0_vis_8.obj": "d751e2ad68ca735b0c3b0f8f11f7364026fe64166ebf4aab69446d4465c6129d",
    "robots/panda/obj_meshes/link0_vis/link0_vis_9.obj": "19817601101caeea79826ffe057ad0481b97f60e80870ee768fe32b6855ab9d2",
    "robots/panda/obj_meshes/link0_vis/link0_vis_10.obj": "5d879fddef79581242c8d28bc4dea19759712f5d83820b9a7c8bf519035d52d3",
    "robots/panda/obj_meshes/link0_vis/link0_vis_11.obj": "1f47131b0f4a638b64065fa9d7fa0f6d196c7aa56ba717ce9d127d36a67338a5",
    "robots/panda/obj_meshes/link1_vis/link1_vis.obj": "7e6cffc2656cac8c8faa9b43e41cba312b35519c9cc4c5bddd7159f14df50f2d",
    "robots/panda/obj_meshes/link2_vis/link2_vis.obj": "42ada2805819bd9364e567e23b4c1b71b91d9ac02525598d823c14bf8d25dabd",
    "robots/panda/obj_meshes/link3_vis/link3_vis_0.obj": "6a1f18e21663f2acea23752dcb79b2a8e8ae96ab286dd9d90de1d61c0dd87c0b",
    "robots/panda/obj_meshes/link3_vis/link3_vis_1.obj": "73ad9e69c96283cc865424a64e38b53b7cd4385a0ff9834cae91a258ab92cb97",
    "robots/panda/obj_meshes/link3_vis/link3_vis_2.obj": "9cd5a95e3599005bfc76e3700f1e3b3051efe07665b0ae6efbce75860a89e7f9",
    "robots/panda/obj_meshes/link3_vis/link3_vis_3.obj": "01f69ca50a96cceb1bc1a0fcb4de9a7fe2b5b11d1d2e2a5c445723acef7eb483",
    "robots/panda/obj_meshes/link4_vis/link4_vis_0.obj": "76f42fd26edf4a6b78b055d3b48c4df59cebb93ffc36fc6e6e6c8d441dbec3c9",
    "robots/panda/obj_meshes/link4_vis/link4_vis_1.obj": "85907c1c058ea1133cd6cf5a23535a1b77257b4852c753e08cbf87f79c4003c2",
    "robots/panda/obj_meshes/link4_vis/link4_vis_2.obj": "a019f7f862b782af509f649050ef45354ff73642742dea7525d8e1369a07fd94",
    "robots/panda/obj_meshes/link4_vis/link4_vis_3.obj": "b0fcc4417a0680860ee11af60df227ecc328b4b1c66908b9872dedfa8620d992",
    "robots/panda/obj_meshes/link5_vis/link5_vis_0.obj": "e30aa36ca950b2b57ba695423ee30da5da662b1a70b72d1533c5cd435b88355d",
    "robots/panda/obj_meshes/link5_vis/link5_vis_1.obj": "1d4089d9f2d26ef677ff42b27a2cb4ba9691a8fcd19ac665ac5203b23d22b876",
    "robots/panda/obj_meshes/link5_vis/link5_vis_2.obj": "c095257424ff95526d2ebab4f396833a2d77227e0d2b3bb899a0019d19c38c49",
    "robots/panda/obj_meshes/link6_vis/link6_vis_0.obj": "ca3ca6f238a0ed1138bfd5d11982f610d96dfc98d2d663646f07fc4c2a3ea7b0",
    "robots/panda/obj_meshes/link6_vis/link6_vis_1.obj": "a96dc760e3b8b0f6ab4e098248e4019e67ec9fcf404c6ab944e216dfc752e590",
    "robots/panda/obj_meshes/link6_vis/link6_vis_2.obj": "bef85a944a58e7032a765cbb10445ac44450fe047f3fefe501e3a3ac90dd6caf",
    "robots/panda/obj_meshes/link6_vis/link6_vis_3.obj": "a8f1f77b3978a16fcc8b4dd00af50431d1bca26576ef92f73d90d984dd188211",
    "robots/panda/obj_meshes/link6_vis/link6_vis_4.obj": "0cf60228d09854089185c5bf9f23004603b3aef874b61b2b8dad7bdcc29178e1",
    "robots/panda/obj_meshes/link6_vis/link6_vis_5.obj": "dfdcbfb610c052e2a4830fbc26a53ec99c0658ec3664a179c5471ff42d6a60de",
    "robots/panda/obj_meshes/link6_vis/link6_vis_6.obj": "b13bafd7d8cee84a07e5a0667da8d1e1d9467112415332f23ef79c582421f8ce",
    "robots/panda/obj_meshes/link6_vis/link6_vis_7.obj": "52d8f9cac4326716f46fad9aa1314491d377b1b36a374258a97aae196b006e51",
    "robots/panda/obj_meshes/link6_vis/link6_vis_8.obj": "5e586f0aaa641cdae0d372bd2fb689600cf13fc629a52ba4ad6076bfa7b0834f",
    "robots/panda/obj_meshes/link6_vis/link6_vis_9.obj": "3a3caf4c3596ff2661d559ee291a9ac7f66a6d943ebfcc417f229de72962d0dc",
    "robots/panda/obj_meshes/link6_vis/link6_vis_10.obj": "915c2eedef0d04869814126a96da1ff70d1fc89fc65ac80021084b00cad5d757",
    "robots/panda/obj_meshes/link6_vis/link6_vis_11.obj": "6edb35baa656d0b647541ab9de4706c4d471ec831e732955f9f4d347f4bc02fb",
    "robots/panda/obj_meshes/link6_vis/link6_vis_12.obj": "5af3b6bdecc4de424eb0217627bf0f6185f126dbb0bc1a7fe39253f0a26f2907",
    "robots/panda/obj_meshes/link6_vis/link6_vis_13.obj": "21dfaf6cb5f27a8593be82cee6ca3023e3829d5f2be5e30af54b5955ea87a554",
    "robots/panda/obj_meshes/link6_vis/link6_vis_14.obj": "8aa89ae8b85fb54400771754d25d6813dfb41299821bc984f37498ac0d9cba14",
    "robots/panda/obj_meshes/link6_vis/link6_vis_15.obj": "a9c3bcfb59c80b0e9f67c62775ea7564f1f11f55faf94b971c7fa2ee436e91bc",
    "robots/panda/obj_meshes/link6_vis/link6_vis_16.obj": "0e76221e7c530dde22117afc57d95d48ddf30a5e586e3bd99ba6777a30b50e58",
    "robots/panda/obj_meshes/link7_vis/link7_vis_0.obj": "4a43571b6feb5dbb0b6f5b3d0a06f51f356371d27a10fc580c985107db16f2ac",
    "robots/panda/obj_meshes/link7_vis/link7_vis_1.obj": "0fefd18ce20e90dac5ce7d181e676e6cf7504cca1f050c4d05c098169b417116",
    "robots/panda/obj_meshes/link7_vis/link7_vis_2.obj": "44ae15f4a83bd36f4de3cce78e3f592c8a070ca1fd4539be3b1c58e21d8d8671",
    "robots/panda/obj_meshes/link7_vis/link7_vis_3.obj": "08c6308530928ae7234edd1297039aff02b0d84d8bbfec8d01c5ab104fc4209b",
    "robots/panda/obj_meshes/link7_vis/link7_vis_4.obj": "53e0bffb56a0fe9ebab0f43dc997512287ab14d8f9b2d77f1baf7f0c96367f59",
    "robots/panda/obj_meshes/link7_vis/link7_vis_5.obj": "1fd161fb00e729732950770f20fb6e75c5a5ca1620bceac9d550c54f322d469d",
    "robots/panda/obj_meshes/link7_vis/link7_vis_6.obj": "cd4f2b39adfd4857f922f3104fdd4cef01390265a5f2582c73d97f39dbc1755b",
    "robots/panda/obj_meshes/link7_vis/link7_vis_7.obj": "f4f9e3c8532df4d1588e1c2ff82fae10facfb30a52329b7f595ee37d7bad6229",
}
DIST_INFO = f"robosuite-{ROBOSUITE_VERSION}.dist-info/licenses/"
# installed name -> (member of the wheel, sha256)
LEGAL = {
    "LICENSE": (DIST_INFO + "LICENSE", "177978cbece0a4c454c2aaec5b3f145b39270814874c43109da9e829c39d9cba"),
    "AUTHORS": (DIST_INFO + "AUTHORS", "f976ae6ad68fea99981c933bb63e4ac33cc5b49495c10c507aacd8a8bfbfacb1"),
}
MANIFEST = "MANIFEST.sha256"
SOURCE_TEXT = (
    f"Franka Panda gripper and arm MJCF models with their meshes, extracted unchanged from the\n"
    f"robosuite {ROBOSUITE_VERSION} wheel {WHEEL_NAME} (PyPI, sha256 {WHEEL_SHA256}),\n"
    f"paths relative to its {ASSETS} folder. Licence: MIT, see LICENSE and AUTHORS\n"
    f"(copyright Stanford Vision and Learning Lab and UT Robot Perception and Learning Lab).\n"
    f"Installed by scripts/fetch_robot_models.py; MANIFEST.sha256 lists every file (sha256sum -c).\n"
)
REPO = Path(__file__).resolve().parents[1]
DEFAULT_DEST = REPO / ".cache" / "models" / "robosuite"


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def expected_manifest() -> str:
    """The manifest text: ``<sha256>  <path>`` per installed file, sorted by path."""
    entries = dict(FILES)
    entries.update({name: sha for name, (_, sha) in LEGAL.items()})
    entries["SOURCE"] = sha256_bytes(SOURCE_TEXT.encode())
    return "".join(f"{sha}  {path}\n" for path, sha in sorted(entries.items()))


def is_installed(dest: Path) -> bool:
    """True when ``dest`` holds the expected manifest and every file in it has its checksum."""
    manifest = dest / MANIFEST
    want = expected_manifest()
    if not manifest.is_file() or manifest.read_text(encoding="utf-8") != want:
        return False
    for line in want.splitlines():
        sha, path = line.split("  ", 1)
        f = dest / path
        if not f.is_file() or sha256_file(f) != sha:
            return False
    return True


def download_wheel(folder: Path, pip: list[str]) -> Path:
    """pip-download the pinned wheel into ``folder``; returns its path."""
    cmd = [*pip, "download", "--no-deps", "--only-binary=:all:", f"robosuite=={ROBOSUITE_VERSION}",
           "-d", str(folder)]
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)
    wheel = folder / WHEEL_NAME
    if not wheel.is_file():
        sys.exit(f"pip did not produce {WHEEL_NAME} in {folder}: {sorted(p.name for p in folder.iterdir())}")
    return wheel


def check_wheel(wheel: Path) -> None:
    """Exit unless ``wheel`` is the pinned robosuite wheel (size, sha256, MIT licence)."""
    size = wheel.stat().st_size
    if size != WHEEL_SIZE:
        sys.exit(f"{wheel} has {size} bytes, expected {WHEEL_SIZE} (robosuite {ROBOSUITE_VERSION})")
    got = sha256_file(wheel)
    if got != WHEEL_SHA256:
        sys.exit(f"{wheel} has sha256 {got}, expected {WHEEL_SHA256} (robosuite {ROBOSUITE_VERSION})")
    with zipfile.ZipFile(wheel) as z:
        licence = z.read(LEGAL["LICENSE"][0]).decode("utf-8")
    if not licence.startswith("MIT License"):
        sys.exit(f"{LEGAL['LICENSE'][0]} in {wheel.name} is not the MIT licence: {licence[:60]!r}")


def extract(wheel: Path, folder: Path) -> None:
    """Write every pinned file of ``wheel`` below ``folder`` (checked), SOURCE and the manifest."""
    members = {path: (ASSETS + path, sha) for path, sha in FILES.items()} | LEGAL
    with zipfile.ZipFile(wheel) as z:
        for path, (member, want) in sorted(members.items()):
            data = z.read(member)
            if sha256_bytes(data) != want:
                sys.exit(f"{member} in {wheel.name} has sha256 {sha256_bytes(data)}, expected {want}")
            _write(folder / path, data)
    _write(folder / "SOURCE", SOURCE_TEXT.encode())
    _write(folder / MANIFEST, expected_manifest().encode())


def _write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.chmod(path, 0o644)


def install(wheel: Path, dest: Path) -> None:
    """Build the folder beside ``dest``, verify it, then swap it in by rename."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent))
    old = None
    try:
        extract(wheel, tmp)
        os.chmod(tmp, 0o755)
        if not is_installed(tmp):
            sys.exit(f"the extracted folder {tmp} does not match its manifest")
        if dest.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".old", dir=dest.parent))
            os.replace(dest, old / dest.name)
        os.replace(tmp, dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dest", type=Path, default=DEFAULT_DEST, help="folder to install the models into")
    ap.add_argument("--wheel", type=Path, help=f"use this robosuite {ROBOSUITE_VERSION} wheel instead of downloading")
    ap.add_argument("--pip", default=f"{sys.executable} -m pip", help="pip command (default: this python's pip)")
    args = ap.parse_args(argv)

    if is_installed(args.dest):
        print(f"{args.dest} is up to date ({len(FILES)} model files, robosuite {ROBOSUITE_VERSION})")
        return 0
    with tempfile.TemporaryDirectory(prefix="robot_models_") as tmp:
        wheel = args.wheel or download_wheel(Path(tmp), args.pip.split())
        check_wheel(wheel)
        install(wheel, args.dest)
    n = len(expected_manifest().splitlines())
    size = sum(f.stat().st_size for f in args.dest.rglob("*") if f.is_file())
    print(f"installed {args.dest} ({n} files, {size / 1e6:.1f} MB, robosuite {ROBOSUITE_VERSION}, MIT)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
