"""One peer renderer in a process of its own (``python benchmarks/peer_worker.py SPEC.json``),
so that each peer gets its own OpenGL context and environment and a crash in one does not end
the run. The harness asks it for frames one at a time (see ``main``).

SPEC holds the renderer's name, the data (a ``(T, nz, ny, nx)`` float32 ``.npy``), the image
size, the transfer function (colour table over a range, opacity points in alpha per unit world
length) and the sample step in world units. Kept images are written as ``.npy`` (RGB over
black, row 0 at the top).
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np


def cpu_threads() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def volume_property(look: dict, shading: dict | None = None):
    """VTK's volume property for a look (colour table over its range, opacity points in alpha per
    unit world length, unit distance 1): linear interpolation, Blinn-Phong with ``shading``
    (ambient, diffuse, specular, power, with VTK's head light) or none."""
    from vtkmodules.vtkCommonDataModel import vtkPiecewiseFunction
    from vtkmodules.vtkRenderingCore import vtkColorTransferFunction, vtkVolumeProperty

    lo, hi = look["range"]
    table = np.asarray(look["table"], dtype=np.float64)
    colour = vtkColorTransferFunction()
    for i, rgb in enumerate(table):
        colour.AddRGBPoint(lo + (hi - lo) * i / (len(table) - 1), *rgb)
    opacity = vtkPiecewiseFunction()  # clamps beyond its end points, as tspvol does
    for value, alpha in look["opacity"]:
        opacity.AddPoint(value, alpha)
    prop = vtkVolumeProperty()
    prop.SetColor(colour)
    prop.SetScalarOpacity(opacity)
    prop.SetScalarOpacityUnitDistance(1.0)  # alpha per unit world length
    prop.SetInterpolationTypeToLinear()
    if shading:
        prop.ShadeOn()
        prop.SetAmbient(shading["ambient"])
        prop.SetDiffuse(shading["diffuse"])
        prop.SetSpecular(shading["specular"])
        prop.SetSpecularPower(shading["power"])
    else:
        prop.ShadeOff()
    return prop


def offscreen_window(mapper, prop, width: int, height: int):
    """(renderer, window): a volume of ``mapper`` and ``prop`` over black, in an off-screen
    window of that size."""
    from vtkmodules.vtkRenderingCore import vtkRenderer, vtkRenderWindow, vtkVolume

    volume = vtkVolume()
    volume.SetMapper(mapper)
    volume.SetProperty(prop)
    renderer = vtkRenderer()
    renderer.AddVolume(volume)
    renderer.SetBackground(0.0, 0.0, 0.0)
    window = vtkRenderWindow()
    window.SetOffScreenRendering(1)
    window.AddRenderer(renderer)
    window.SetSize(width, height)
    return renderer, window


class VtkPeer:
    """VTK's fixed-point CPU ray caster or its GPU ray caster, off screen, one ray per pixel,
    a fixed sample distance, opacity per unit world length (unit distance 1)."""

    def __init__(self, spec: dict, gpu: bool):
        from vtkmodules import vtkRenderingOpenGL2, vtkRenderingVolumeOpenGL2  # noqa: F401 (factories)
        from vtkmodules.vtkCommonCore import vtkVersion
        from vtkmodules.vtkRenderingVolume import vtkFixedPointVolumeRayCastMapper, vtkGPUVolumeRayCastMapper

        self.width, self.height = spec["width"], spec["height"]
        self.gpu = gpu
        mapper = vtkGPUVolumeRayCastMapper() if gpu else vtkFixedPointVolumeRayCastMapper()
        mapper.SetAutoAdjustSampleDistances(0)  # else VTK coarsens samples to reach a frame rate
        mapper.SetSampleDistance(spec["step"])
        if not gpu:
            mapper.SetImageSampleDistance(1.0)  # one ray per pixel
            if spec.get("threads"):
                mapper.SetNumberOfThreads(int(spec["threads"]))
        renderer, window = offscreen_window(mapper, volume_property(spec["look"]), self.width, self.height)
        self.mapper, self.renderer, self.window = mapper, renderer, window
        self.inputs: dict[int, object] = {}
        self.current = None
        self.info = {"version": vtkVersion.GetVTKVersion(), "window": window.GetClassName()}

    def prepare(self, data: np.ndarray, t: int) -> None:
        """Wraps step t as image data (no copy), outside the timings: a peer's own input format."""
        from vtkmodules.util.numpy_support import numpy_to_vtk
        from vtkmodules.vtkCommonDataModel import vtkImageData

        if t in self.inputs:
            return
        values = np.ascontiguousarray(data[t], dtype=np.float32)
        nz, ny, nx = values.shape
        image = vtkImageData()
        image.SetDimensions(nx, ny, nz)  # x fastest, as the (nz, ny, nx) array
        image.SetSpacing(1.0, 1.0, 1.0)
        image.SetOrigin(0.0, 0.0, 0.0)
        scalars = numpy_to_vtk(values.ravel(), deep=False)
        scalars.SetName("value")
        image.GetPointData().SetScalars(scalars)
        self.inputs[t] = (image, values)  # the array must outlive the VTK view of it

    def render(self, t: int, cam: dict, keep: bool):
        from vtkmodules.vtkCommonCore import vtkUnsignedCharArray

        if self.current != t:
            self.mapper.SetInputData(self.inputs[t][0])
            self.current = t
        c = self.renderer.GetActiveCamera()
        c.SetPosition(*cam["position"])
        c.SetFocalPoint(*cam["look_at"])
        c.SetViewUp(*cam["up"])
        c.ParallelProjectionOn()
        c.SetParallelScale(cam["height"] / 2.0)
        self.renderer.ResetCameraClippingRange()
        self.window.Render()
        self.window.WaitForCompletion()
        pixels = vtkUnsignedCharArray()
        self.window.GetPixelData(0, 0, self.width - 1, self.height - 1, 0, pixels, 0)
        if not keep:
            return None
        from vtkmodules.util.numpy_support import vtk_to_numpy

        rgb = vtk_to_numpy(pixels).reshape(self.height, self.width, -1)[::-1, :, :3]
        return rgb.astype(np.float32) / 255.0

    def threads(self) -> int:
        if self.gpu:  # llvmpipe rasterises with one thread per core unless LP_NUM_THREADS says
            return int(os.environ.get("LP_NUM_THREADS", cpu_threads()))
        return int(self.mapper.GetNumberOfThreads())

    def finish(self) -> dict:
        caps = self.window.ReportCapabilities() or ""
        for line in caps.splitlines():
            if "renderer string" in line:
                self.info["gl_renderer"] = line.split(":", 1)[1].strip()
        return self.info


class YtPeer:
    """yt's volume renderer with a plane-parallel lens. Its opacity is per fraction of the whole
    ray, so alpha per unit length is multiplied by the ray's length; it takes ``num_samples``
    samples in every cell a ray crosses, so the sample distance can only be approximated."""

    def __init__(self, spec: dict):
        import yt

        yt.set_log_level(40)
        self.yt = yt
        self.spec = spec
        self.width, self.height = spec["width"], spec["height"]
        self.nthreads = int(spec.get("threads") or cpu_threads())
        self.inputs: dict[int, object] = {}
        self.scene = None
        self.current = None
        self.info = {"version": yt.__version__}

    def prepare(self, data: np.ndarray, t: int) -> None:
        if t in self.inputs:
            return
        values = np.asarray(data[t], dtype=np.float64)
        nz, ny, nx = values.shape
        # Cell-centred data: cell i's centre at i, as tspvol's voxel i.
        bbox = np.array([[-0.5, nx - 0.5], [-0.5, ny - 0.5], [-0.5, nz - 0.5]])
        self.inputs[t] = self.yt.load_uniform_grid({"value": (values.transpose(2, 1, 0).copy(), "")}, (nx, ny, nz),
                                                   bbox=bbox, length_unit=1.0, nprocs=1)

    def _scene(self, t: int):
        """A scene for step t: yt builds its brick tree (and the vertex-centred values it
        samples) per data set, so this is part of the cost of a new step."""
        yt = self.yt
        ds = self.inputs[t]
        scene = yt.create_scene(ds, ("stream", "value"), lens_type="plane-parallel")
        source = scene[0]
        source.log_field = False
        source.num_threads = self.nthreads
        return scene, source, ds

    def _transfer_function(self, depth: float):
        look = self.spec["look"]
        lo, hi = look["range"]
        vals = [p[0] for p in look["opacity"]]
        # yt drops values on or outside its bounds: pad them slightly.
        pad = 1e-6 * max(hi - lo, 1e-30)
        bounds = (min(lo, vals[0]) - pad, max(hi, vals[-1]) + pad)
        tf = self.yt.ColorTransferFunction(bounds, nbins=4096, grey_opacity=True)
        x = tf.alpha.x
        table = np.asarray(look["table"], dtype=np.float64)
        where = np.clip((x - lo) / (hi - lo), 0.0, 1.0) * (len(table) - 1)
        for k, channel in enumerate(tf.funcs[:3]):
            channel.y = np.interp(where, np.arange(len(table)), table[:, k])
        tf.alpha.y = np.interp(x, vals, [p[1] for p in look["opacity"]]) * depth
        return tf

    def render(self, t: int, cam: dict, keep: bool):
        if self.current != t:
            self.scene, self.source, self.ds = self._scene(t)
            self.current = t
        ds, scene, source = self.ds, self.scene, self.source
        camera = scene.camera
        camera.resolution = (self.width, self.height)
        lo, hi = ds.domain_left_edge.d, ds.domain_right_edge.d
        depth = float(np.linalg.norm(hi - lo))
        camera.set_width(ds.arr([cam["height"], cam["height"], depth], "code_length"))
        camera.set_position(ds.arr(cam["position"], "code_length"), north_vector=np.array(cam["up"]))
        camera.set_focus(ds.arr(cam["look_at"], "code_length"))
        direction = np.asarray(cam["look_at"]) - np.asarray(cam["position"])
        direction /= np.linalg.norm(direction)
        crossings = float(np.abs(direction).sum())  # cells crossed per unit length (unit cells)
        self.num_samples = max(1, round(1.0 / (self.spec["step"] * crossings)))
        self.mean_step = 1.0 / (self.num_samples * crossings)
        source.num_samples = self.num_samples
        source.transfer_function = self._transfer_function(depth)
        image = np.asarray(scene.render())
        if not keep:
            return None
        # yt's image is indexed [x, y]; its RGB accumulates premultiplied colour (over black).
        return np.ascontiguousarray(image[..., :3].transpose(1, 0, 2), dtype=np.float32)

    def threads(self) -> int:
        return self.nthreads

    def finish(self) -> dict:
        self.info.update(num_samples=self.num_samples, mean_step=self.mean_step)
        return self.info


def main(spec_path: str) -> None:
    """Answers one JSON line per request on standard input: a frame ``{"t", "camera", "keep"}``
    gets ``{"ms", "cpu_ms"}`` (wall and process CPU time of the render, after the step's data is
    wrapped untimed); ``{"finish": true}`` gets the peer's description and ends the process.
    Frames are requested one at a time so that the harness can interleave renderers."""
    with open(spec_path) as f:
        spec = json.load(f)
    data = np.load(spec["data"], mmap_mode="r")
    name = spec["renderer"]
    peer = YtPeer(spec) if name == "yt" else VtkPeer(spec, gpu=(name == "vtk_gpu"))
    reply({"ready": True})
    for line in sys.stdin:
        request = json.loads(line)
        if request.get("finish"):
            reply({"renderer": name, "threads": peer.threads(), **peer.finish()})
            return
        peer.prepare(data, request["t"])
        wall, cpu = time.perf_counter(), time.process_time()
        rgb = peer.render(request["t"], request["camera"], bool(request.get("keep")))
        ms, cpu_ms = (time.perf_counter() - wall) * 1e3, (time.process_time() - cpu) * 1e3
        if rgb is not None:
            np.save(request["keep"], rgb)
        reply({"ms": ms, "cpu_ms": cpu_ms})


def reply(message: dict) -> None:
    # Libraries may print to stdout too: replies are the lines that start with this marker.
    sys.stdout.write("\n@@ " + json.dumps(message) + "\n")
    sys.stdout.flush()


if __name__ == "__main__":
    main(sys.argv[1])
