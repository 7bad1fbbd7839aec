"""The Blender extension: `build.py package` writes a zip that Blender's own extension
tool accepts, with tandem_core wheels, and that installs into a clean user folder and
renders there with the installed engine (not this checkout's)."""

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parent.parent

INSTALL_AND_RENDER = r"""
import os, sys
zip_path, out = sys.argv[1], sys.argv[2]
import bpy
import numpy
# Neither this checkout nor the development venv's tandem_core may serve the render:
# drop the venv's site-packages from the search path now that bpy and numpy are loaded.
for p in [p for p in sys.path if p.endswith("site-packages") and ".venv" in p]:
    sys.path.remove(p)
assert "tandem_core" not in sys.modules and "addon" not in sys.modules
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
import tandem_core
print("TANDEM_CORE", tandem_core.__file__)
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.preferences.addon_enable(module="bl_ext.user_default.tandem")
scene = bpy.context.scene
bpy.ops.mesh.primitive_plane_add(size=4)
bpy.ops.object.light_add(type="POINT", location=(0, 0, 2))
bpy.context.active_object.data.energy = 200
bpy.ops.object.camera_add(location=(0, 0, 6))
scene.camera = bpy.context.active_object
scene.render.engine = "TANDEM"
scene.render.resolution_x = scene.render.resolution_y = 32
scene.render.filepath = out
scene.render.image_settings.file_format = "PNG"
bpy.ops.render.render(write_still=True)
"""


@pytest.fixture(scope="module")
def package():
    result = subprocess.run(
        [sys.executable, str(ROOT / "build.py"), "package"], cwd=ROOT, capture_output=True, text=True, timeout=1200
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    archives = sorted((ROOT / "dist").glob("tandem-*.zip"))
    assert archives, result.stdout
    return archives[-1]


def test_package_holds_the_add_on_and_its_wheels(package):
    with zipfile.ZipFile(package) as z:
        names = z.namelist()
        manifest = z.read("blender_manifest.toml").decode()
    assert "__init__.py" in names and "engine.py" in names and "export/mesh.py" in names
    wheels = [n for n in names if n.startswith("wheels/") and n.endswith(".whl")]
    assert any("-cp311-" in w for w in wheels), wheels
    assert all(f'"./{w}"' in manifest for w in wheels) and "platforms" in manifest
    assert not any("__pycache__" in n for n in names)


def test_installed_extension_renders(package, tmp_path):
    out = tmp_path / "render.png"
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    result = subprocess.run(
        [sys.executable, "-c", INSTALL_AND_RENDER, str(package), str(out)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    line = next(line for line in result.stdout.splitlines() if line.startswith("TANDEM_CORE"))
    assert str(tmp_path / "user") in line, line
    image = np.asarray(Image.open(out), np.float32) / 255.0
    assert image.shape[:2] == (32, 32) and image[..., :3].max() > 0.05
