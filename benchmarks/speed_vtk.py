"""VTK's fixed-point CPU ray caster in a process of its own, for ``speed.py``
(``python benchmarks/speed_vtk.py SPEC.json``): one ray per pixel, a fixed sample distance,
opacity per unit world length, optional Blinn-Phong shading with VTK's head light, orthographic
or perspective cameras. It answers one JSON line per request on standard input, as
``peer_worker.py`` does: ``{"camera", "keep"}`` gets ``{"ms", "cpu_ms"}`` (wall and process CPU
time of ``Render`` up to ``WaitForCompletion``); ``{"finish": true}`` gets the version, the
threads and the peak resident memory, and ends the process.

SPEC: ``data`` (a ``(nz, ny, nx)`` or ``(1, nz, ny, nx)`` float32 ``.npy``), ``width``,
``height``, ``look`` (colour table over ``range``, opacity points in alpha per unit length),
``step`` (world units), ``shading`` (bool), ``threads``.
"""

from __future__ import annotations

import json
import resource
import sys
import time

import numpy as np

from peer_worker import offscreen_window, volume_property

# tspvol's Blinn-Phong (docs/design.md, Classification): VTK's ambient, diffuse, specular and
# specular power mean the same with its head light.
SHADING = {"ambient": 0.3, "diffuse": 0.7, "specular": 0.25, "power": 24.0}


class Vtk:
    def __init__(self, spec: dict, values: np.ndarray):
        from vtkmodules import vtkRenderingOpenGL2, vtkRenderingVolumeOpenGL2  # noqa: F401 (factories)
        from vtkmodules.util.numpy_support import numpy_to_vtk
        from vtkmodules.vtkCommonCore import vtkVersion
        from vtkmodules.vtkCommonDataModel import vtkImageData
        from vtkmodules.vtkRenderingVolume import vtkFixedPointVolumeRayCastMapper

        self.width, self.height = spec["width"], spec["height"]
        mapper = vtkFixedPointVolumeRayCastMapper()
        mapper.SetAutoAdjustSampleDistances(0)  # else VTK coarsens samples to reach a frame rate
        mapper.SetSampleDistance(spec["step"])
        mapper.SetImageSampleDistance(1.0)  # one ray per pixel
        mapper.SetNumberOfThreads(int(spec["threads"]))
        prop = volume_property(spec["look"], SHADING if spec["shading"] else None)
        nz, ny, nx = values.shape
        image = vtkImageData()
        image.SetDimensions(nx, ny, nz)  # x fastest, as the (nz, ny, nx) array
        image.SetSpacing(1.0, 1.0, 1.0)
        image.SetOrigin(0.0, 0.0, 0.0)
        scalars = numpy_to_vtk(values.ravel(), deep=False)
        scalars.SetName("value")
        image.GetPointData().SetScalars(scalars)
        self._keep = (image, values)  # the array must outlive VTK's view of it
        mapper.SetInputData(image)
        renderer, window = offscreen_window(mapper, prop, self.width, self.height)
        self.mapper, self.renderer, self.window = mapper, renderer, window
        self.info = {"version": vtkVersion.GetVTKVersion(), "threads": int(mapper.GetNumberOfThreads())}

    def render(self, cam: dict, keep: str | None):
        from vtkmodules.vtkCommonCore import vtkUnsignedCharArray

        c = self.renderer.GetActiveCamera()
        c.SetPosition(*cam["position"])
        c.SetFocalPoint(*cam["look_at"])
        c.SetViewUp(*cam["up"])
        if cam.get("fov") is None:
            c.ParallelProjectionOn()
            c.SetParallelScale(cam["height"] / 2.0)
        else:
            c.ParallelProjectionOff()
            c.SetViewAngle(cam["fov"])
        self.renderer.ResetCameraClippingRange()
        wall, cpu = time.perf_counter(), time.process_time()
        self.window.Render()
        self.window.WaitForCompletion()
        ms, cpu_ms = (time.perf_counter() - wall) * 1e3, (time.process_time() - cpu) * 1e3
        if keep:
            from vtkmodules.util.numpy_support import vtk_to_numpy

            pixels = vtkUnsignedCharArray()
            self.window.GetPixelData(0, 0, self.width - 1, self.height - 1, 0, pixels, 0)
            rgb = vtk_to_numpy(pixels).reshape(self.height, self.width, -1)[::-1, :, :3]
            np.save(keep, rgb.astype(np.float32) / 255.0)
        return ms, cpu_ms


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(spec_path: str) -> None:
    with open(spec_path) as f:
        spec = json.load(f)
    values = np.load(spec["data"], mmap_mode="r")
    values = np.ascontiguousarray(values.reshape(values.shape[-3:]), dtype=np.float32)
    peer = Vtk(spec, values)
    reply({"ready": True})
    for line in sys.stdin:
        request = json.loads(line)
        if request.get("finish"):
            reply({**peer.info, "peak_rss_mb": peak_rss_mb()})
            return
        ms, cpu_ms = peer.render(request["camera"], request.get("keep"))
        reply({"ms": ms, "cpu_ms": cpu_ms})


def reply(message: dict) -> None:
    # Libraries may print to stdout too: replies are the lines that start with this marker.
    sys.stdout.write("\n@@ " + json.dumps(message) + "\n")
    sys.stdout.flush()


if __name__ == "__main__":
    main(sys.argv[1])
