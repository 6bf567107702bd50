#!/usr/bin/env python3
"""Writes the seed corpora of the fuzz targets (tests/fuzz/corpus/<target>/):
a few small valid inputs each, stdlib only. Run from the repository root;
the output is committed, so this is needed only to change the seeds."""
import json, os, shutil, struct, zlib

OUT = "tests/fuzz/corpus"


def put(target, name, data):
    d = os.path.join(OUT, target)
    os.makedirs(d, exist_ok=True)
    mode = "wb" if isinstance(data, bytes) else "w"
    with open(os.path.join(d, name), mode) as f:
        f.write(data)


def dump(obj):
    return json.dumps(obj, separators=(",", ":")) + "\n"


K = [800.0, 0, 31.5, 0, 800.0, 23.5, 0, 0, 1]
DIST = [-0.05, 0.01, 0.0, 0.0, 0.0]
R_WC = [1, 0, 0, 0, -1, 0, 0, 0, -1]
T_WC = [0.0, 0.0, 700.0]
R_SC = [1, 0, 0, 0, 1, 0, 0, 0, 1]
T_SC = [-100.0, -60.0, 400.0]


def camera(pose=True):
    c = {"width": 64, "height": 48, "bit_depth": 12, "K": K, "dist": DIST}
    if pose:
        c.update({"R_wc": R_WC, "t_wc_mm": T_WC})
    return c


def screen(sag=None, pose=True):
    s = {"width_px": 640, "height_px": 360, "pitch_mm": [0.25, 0.25], "sag": sag}
    if pose:
        s.update({"R_sc": R_SC, "t_sc_mm": T_SC})
    return s


def frames(periods, steps):
    out = []
    for axis, ps in periods.items():
        for T in ps:
            for n in range(steps):
                out.append({"file": "frames/%s_T%g_n%d.png" % (axis, T, n), "axis": axis, "period_px": T,
                            "step": n, "steps": steps, "mean": 0.5, "amp": 0.45})
    return out


def datasets():
    put("dataset_json", "minimal.json", dump({
        "format": "pmd-dataset/1", "camera": camera(), "screen": screen(),
        "wafer": {"diameter_mm": 150.0, "nominal_z_mm": 0.0, "seed_xy_mm": [0.0, 0.0]},
        "frames": frames({"u": [680.0], "v": [400.0]}, 3), "truth": {}}))
    put("dataset_json", "two_periods_sag.json", dump({
        "format": "pmd-dataset/1", "camera": camera(),
        "screen": screen({"model": "grid", "nx": 2, "ny": 2, "u0": 0, "v0": 0, "du": 640, "dv": 360,
                          "z_mm": [0.0, 0.01, -0.01, 0.0]}),
        "wafer": {"diameter_mm": 300.0},
        "frames": frames({"u": [680.0, 32.0], "v": [400.0, 32.0]}, 4),
        "truth": {"surface": {"type": "sphere", "radius_mm": 500, "apex_z_mm": 0}}}))
    put("dataset_json", "calibration_kind.json", dump({
        "format": "pmd-dataset/1", "camera": camera(pose=False), "screen": screen(pose=False),
        "frames": frames({"u": [680.0], "v": [400.0]}, 3)}))
    shutil.copy("tests/data/handmade/dataset.json", os.path.join(OUT, "dataset_json", "handmade.json"))


def residuals(n=100):
    return {"count": n, "rms_mm": 0.001, "rms_px": 0.05, "median_mm": 0.0008, "p95_mm": 0.002, "max_mm": 0.004}


STD = {"fx": 0.5, "fy": 0.5, "cx": 0.3, "cy": 0.3, "k1": 1e-4, "k2": 1e-4, "p1": 1e-5, "p2": 1e-5, "k3": 0.0}
HASH = "ab" * 32


def calibrations():
    mirrors = [{"dataset": "poses/p%d" % i, "normal_c": [0.0, 0.0, -1.0], "distance_mm": 500.0 + i,
                "normal_std_deg": 0.01, "distance_std_mm": 0.02, "residuals": residuals()} for i in range(3)]
    base = {
        "format": "pmd-calibration/1",
        "camera": {"width": 64, "height": 48, "K": K, "dist": DIST},
        "screen": screen(),
        "mirrors": mirrors, "stage": None,
        "uncertainty": {"camera": {"rms_px": 0.1, "std": STD},
                        "screen": {"rotation_std_deg": [0.01, 0.01, 0.02], "translation_std_mm": [0.1, 0.1, 0.2]},
                        "sigma0_mm": 0.001},
        "residuals": {"all_poses": residuals(300), "without_sag": residuals(300), "sag_pv_mm": 0.0},
        "sources": [{"role": "camera", "path": "camera.json", "sha256": HASH},
                    {"role": "pose", "path": "poses/p0", "sha256": HASH}],
        "created": "2025-11-20T14:03:07Z", "software": "pmd-lab 0.1.0", "method": {}, "warnings": []}
    put("calibration_json", "no_stage.json", dump(base))
    staged = json.loads(json.dumps(base))
    staged["camera"].update({"R_wc": R_WC, "t_wc_mm": T_WC})
    staged["screen"]["sag"] = {"model": "grid", "nx": 2, "ny": 2, "u0": 0, "v0": 0, "du": 640, "dv": 360,
                               "z_mm": [0.0, 0.01, -0.01, 0.0]}
    staged["stage"] = {"dataset": "flat", "flat_thickness_mm": 6.0, "orientation": "notch",
                       "edge_diameter_mm": 300.0, "edge_rms_mm": 0.05, "residuals": residuals()}
    staged["uncertainty"]["stage"] = {"normal_std_deg": 0.01, "distance_std_mm": 0.01, "centre_std_mm": 0.05,
                                      "orientation_std_deg": 0.02}
    staged["warnings"] = ["screen sag PV 0.02 mm"]
    put("calibration_json", "stage_sag.json", dump(staged))


def cameras():
    put("camera_json", "camera.json", dump({
        "format": "pmd-camera/1", "width": 64, "height": 48, "K": K, "dist": DIST, "rms_px": 0.08, "std": STD,
        "board": {"cols": 9, "rows": 6, "square_mm": 10.0},
        "images": [{"file": "board/%02d.png" % i, "detected": i != 2, "rms_px": 0.07 if i != 2 else None}
                   for i in range(4)],
        "sources": [{"role": "board_image", "path": "board/00.png", "sha256": HASH}],
        "created": "2025-11-20T14:03:07Z", "warnings": []}))
    put("camera_json", "bare.json", dump({"format": "pmd-camera/1", "width": 1920, "height": 1200, "K": K,
                                          "dist": DIST, "rms_px": 0.1, "std": STD}))
    # The detected views (calibrate screen --joint), and a ChArUco board
    # with what the fit held.
    view = {"image": "b1.png", "board_mm": [0, 0, 0, 25, 0, 0, 0, 25, 0],
            "pixel": [100.25, 200.5, 130.125, 201, 99.5, 231.75], "R": [1, 0, 0, 0, 1, 0, 0, 0, 1],
            "t_mm": [-40, 12.5, 600]}
    with_views = json.loads(open(os.path.join(OUT, "camera_json", "camera.json")).read())
    with_views["views"] = [view]
    put("camera_json", "views.json", dump(with_views))
    charuco = dict(with_views)
    charuco["board"] = {"type": "charuco", "squares_x": 12, "squares_y": 9, "square_mm": 30.0, "marker_mm": 22.0,
                        "dictionary": "5x5_100"}
    charuco["fit"] = {"square_pixels": True, "fix_k3": False, "fix_tangential": False}
    put("camera_json", "charuco.json", dump(charuco))


def scenes():
    os.makedirs(os.path.join(OUT, "scene_json"), exist_ok=True)
    for name in ("wafer200_sphere.json", "wafer300_bow_bump.json", "wafer300_pre.json"):
        shutil.copy(os.path.join("firmware/sim/scenes", name), os.path.join(OUT, "scene_json", name))
    put("scene_json", "map_surface.json", dump({
        "format": "pmd-scene/1", "wafer": {"diameter_mm": 100.0, "notch": False},
        "camera": camera(), "screen": screen(),
        "surface": {"type": "sum", "terms": [
            {"type": "map", "grid": {"x0_mm": -60, "y0_mm": -60, "dx_mm": 40, "dy_mm": 40, "nx": 4, "ny": 4},
             "z_mm": [0.0] * 16},
            {"type": "polynomial", "norm_radius_mm": 50, "terms": [[2, 0, 0.001], [0, 2, 0.001]]}]},
        "render": {"bit_depth": 10, "blur_sigma_px": 0.5, "seed": 7},
        "rear_reflection": {"thickness_mm": 0.775, "refractive_index": 1.5, "m2_over_m1": 0.1},
        "sequence": {"periods_u_px": [680.0, 32.0], "periods_v_px": [400.0, 32.0], "steps": 4}}))


def png(width, height, depth, rows):
    if depth == 16:
        raw = b"".join(b"\x00" + b"".join(struct.pack(">H", p) for p in row) for row in rows)
    else:
        raw = b"".join(b"\x00" + bytes(row) for row in rows)

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)
    ihdr = struct.pack(">IIBBBBB", width, height, depth, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")


def pngs():
    put("png", "gray8_4x3.png", png(4, 3, 8, [[(x * 60 + y * 10) % 256 for x in range(4)] for y in range(3)]))
    put("png", "gray16_5x4.png", png(5, 4, 16, [[(x * 800 + y * 97) % 4096 for x in range(5)] for y in range(4)]))
    put("png", "gray16_1x1.png", png(1, 1, 16, [[4095]]))
    shutil.copy("tests/data/handmade/frames/u_256_0.png", os.path.join(OUT, "png", "handmade_40x30.png"))


def tiff(width, height, values, little=True, big=False):
    """Uncompressed single-channel float32 TIFF, one strip."""
    e = "<" if little else ">"
    pixels = struct.pack(e + "%df" % len(values), *values)
    tags = [(256, 4, 1, width), (257, 4, 1, height), (258, 3, 1, 32), (259, 3, 1, 1), (262, 3, 1, 1),
            (273, 4, 1, 0), (277, 3, 1, 1), (278, 4, 1, height), (279, 4, 1, len(pixels)), (339, 3, 1, 3)]
    if not big:
        ifd_at = 8 + len(pixels)
        head = (b"II" if little else b"MM") + struct.pack(e + "HI", 42, ifd_at)
        entries = b""
        for tag, typ, count, value in tags:
            if tag == 273:
                value = 8
            v = struct.pack(e + "H", value) + b"\0\0" if typ == 3 else struct.pack(e + "I", value)
            entries += struct.pack(e + "HHI", tag, typ, count) + v
        return head + pixels + struct.pack(e + "H", len(tags)) + entries + struct.pack(e + "I", 0)
    ifd_at = 16 + len(pixels)
    head = (b"II" if little else b"MM") + struct.pack(e + "HHHQ", 43, 8, 0, ifd_at)
    entries = b""
    for tag, typ, count, value in tags:
        if tag == 273:
            value = 16
        v = struct.pack(e + "H", value) + b"\0" * 6 if typ == 3 else struct.pack(e + "I", value) + b"\0" * 4
        entries += struct.pack(e + "HHQ", tag, typ, count) + v
    return head + pixels + struct.pack(e + "Q", len(tags)) + entries + struct.pack(e + "Q", 0)


def tiffs():
    vals = [0.5, -1.25, float("nan"), 3.0, 1e-3, 2.5]
    put("tiff", "le_3x2.tif", tiff(3, 2, vals))
    put("tiff", "be_2x3.tif", tiff(2, 3, vals, little=False))
    put("tiff", "bigtiff_3x2.tif", tiff(3, 2, vals, big=True))


if __name__ == "__main__":
    datasets()
    calibrations()
    cameras()
    scenes()
    pngs()
    tiffs()
