"""pybullet's EGL renderer plugin: loading it into a client, and the error when a renderer cannot be used.

Its own module so that the world (which loads the plugin) and the stereo renderer (which builds worlds in its
worker) both depend on it rather than on each other.
"""

from __future__ import annotations

__all__ = ["RenderError", "load_egl_plugin"]


class RenderError(RuntimeError):
    """The requested renderer cannot be used."""


def load_egl_plugin(client) -> int:
    """Load pybullet's EGL renderer plugin into ``client``; returns the plugin id (raises if it can't)."""
    import os
    import pkgutil

    # Mesa's software rasteriser (llvmpipe, where no GPU is there) starts one raster thread per
    # core by default. The eyes are drawn by two processes at once (the right eye in a worker),
    # and their raster threads then fight for the same cores: a pair takes the sum of both
    # renders instead of the longer one. Drawing in the calling thread gives the same pixels.
    # An explicit LP_NUM_THREADS is kept; a GPU driver ignores it.
    os.environ.setdefault("LP_NUM_THREADS", "0")
    loader = pkgutil.get_loader("eglRenderer")
    if loader is None:
        raise RenderError("the pybullet EGL renderer plugin (eglRenderer) is not installed")
    plugin = client.loadPlugin(loader.get_filename(), "_eglRendererPlugin")
    if plugin < 0:
        raise RenderError("the pybullet EGL renderer plugin did not load (no EGL device?)")
    return plugin
