"""The 3D views' lighting (live view, track editor's scene, report replay), without viser's
default environment map.

With no environment map configured, the viser client loads its built-in HDR image, dims its
canvas to 5 % opacity until the image has loaded and been prefiltered for reflections, then
fades it in: on software WebGL (a machine without a GPU, a browser in a VM) that kept the
whole scene faint for 8-15 s after the page opened (issue 23). Nothing we draw reflects: the
default directional lights (shadows off, costly there too) and a hemisphere light light our
primitives at once.
"""

from __future__ import annotations


def light_scene(scene) -> None:
    """Light `scene` (a viser SceneApi: the server's or a client's) with no environment map."""
    scene.configure_environment_map(hdri=None)
    scene.configure_default_lights(enabled=True, cast_shadow=False)
    scene.add_light_hemisphere("/lights/sky", sky_color=(255, 255, 255), ground_color=(160, 160, 170),
                               intensity=1.2)
