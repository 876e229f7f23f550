#!/usr/bin/env python
"""Convert GraspIt! virtual contacts onto URDF links: robots/<robot>/graspit/... -> robots/<robot>/hand_contacts.toml.

GraspIt link frames (DH chains, mm) differ from URDF link frames. For each GraspIt link holding contacts this
script finds T_urdflink_graspitlink from the two kinematic models and *checks* it on the geometry:

1. GraspIt FK (scripts/graspit_model.py) gives T_palm_glink(d) at GraspIt DOF values d (GraspIt palm frame =
   the URDF palm frame, ``[hand] palm``; the palm meshes are compared to confirm it).
2. URDF FK (reachgrasp.grasping.hand) at the congruent joint values ``[hand.dofs] graspit_joint_map`` gives T_palm_ulink.
3. The URDF link is the one whose collision mesh the GraspIt link mesh lies on (mean vertex distance); the
   finger assignment is therefore geometric, not by name (the Fetch's GraspIt "l" finger is the URDF "r").
4. T_ulink_glink = T_palm_ulink^-1 T_palm_glink must be the same at several d (checks the DOF mapping).

Then each contact (mm, GraspIt link frame) becomes position (m) / normal in the URDF link frame. The output is
committed; run time never reads GraspIt XML. Usage::

    python scripts/convert_graspit_contacts.py fetch staubli_barrett [--check-only]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from graspit_model import load_eigengrasps, load_graspit_hand, read_iv_mesh  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

# Which GraspIt model each robot uses (relative to robots/<robot>/), and its link-geometry source.
MODELS = {
    "fetch": {"xml": "graspit/fetch_gripper/fetch_gripper.xml", "mesh": "iv", "mesh_scale": 1.0},  # .iv in m
    "staubli_barrett": {"xml": "graspit/hand/BarrettBH8_280/BarrettBH8_280.xml", "mesh": "stl_mm", "mesh_scale": 1e-3},
}


def graspit_link_vertices(robot: str, xml_path: Path, geom_xml: str) -> np.ndarray:
    """Vertices (mm, GraspIt link frame) of a GraspIt link, from its .iv (Fetch) or the stl_mm conversion."""
    import trimesh

    spec = MODELS[robot]
    stem = Path(geom_xml).stem
    if spec["mesh"] == "iv":
        V, _ = read_iv_mesh(xml_path.parent / "iv" / f"{stem}.iv")
        return V * 1000.0 if spec["mesh_scale"] == 1.0 else V  # fetch iv are metres with geometryScaling 1000
    return np.asarray(trimesh.load(xml_path.parent / "stl_mm" / f"{stem}.stl").vertices)


def surface_distance(mesh, points: np.ndarray) -> np.ndarray:
    import trimesh

    return trimesh.proximity.closest_point(mesh, points)[1]


def convert(robot: str, check_only: bool = False) -> dict:
    from reachgrasp.grasping.hand import Hand

    hand = Hand.load(robot, with_contacts=False)
    cfg = hand.robot_config
    spec = MODELS[robot]
    xml_path = cfg.root / spec["xml"]
    G = load_graspit_hand(xml_path)
    meshes = hand.link_meshes()  # URDF collision meshes (trimesh) in their link frames, m

    # GraspIt-congruent URDF joint values: q = A d + b
    A = np.zeros((len(hand.joint_names), G.n_dof))
    b = np.zeros(len(hand.joint_names))
    for k, d in enumerate(hand.config.dofs):
        for j, (r, o) in d.graspit_joint_map.items():
            i = hand.joint_names.index(j)
            A[i, k], b[i] = r, o
    E, origin = load_eigengrasps(xml_path.parent / G.eigen_file, G.n_dof) if G.eigen_file else (None, None)
    lim = G.dof_limits()
    ref = [0.5 * (lim[:, 0] + lim[:, 1]), lim[:, 0] + 0.1 * (lim[:, 1] - lim[:, 0]),
           lim[:, 0] + 0.8 * (lim[:, 1] - lim[:, 0])]
    if origin is not None:
        ref.insert(0, np.clip(origin, lim[:, 0], lim[:, 1]))

    def T_palm_ulinks(d: np.ndarray) -> np.ndarray:
        return hand.link_transforms_from_joints((A @ d + b)[None])[0]

    report = {"robot": robot, "graspit_model": spec["xml"], "links": {}}
    used = sorted({(c.finger, c.link) for c in G.contacts})
    mapping: dict[tuple[int, int], tuple[str, np.ndarray]] = {}
    for fl in [(-1, 0)] + [u for u in used if u[0] >= 0]:
        Vg = graspit_link_vertices(robot, xml_path, G.link_geometry_file(*fl))
        d0 = ref[0]
        Tg = G.link_transform(fl[0], fl[1], d0)
        Vp = (Vg @ Tg[:3, :3].T + Tg[:3, 3]) / 1000.0  # GraspIt palm frame = URDF palm frame, m
        Tu = T_palm_ulinks(d0)
        scores = {}
        for li, name in enumerate(hand.link_names):
            Ti = np.linalg.inv(Tu[li])
            scores[name] = float(np.mean(surface_distance(meshes[name], Vp @ Ti[:3, :3].T + Ti[:3, 3])))
        best = min(scores, key=scores.get)
        li = hand.link_names.index(best)
        T_ul_gl = np.linalg.inv(Tu[li]) @ _mm_to_m(Tg)
        # constancy over DOF values, and geometric agreement at each
        dev_t, dev_r, mean_d, max_d = 0.0, 0.0, [], []
        for d in ref:
            Tg_d = _mm_to_m(G.link_transform(fl[0], fl[1], d))
            T_d = np.linalg.inv(T_palm_ulinks(d)[li]) @ Tg_d
            dev_t = max(dev_t, float(np.linalg.norm(T_d[:3, 3] - T_ul_gl[:3, 3])))
            c = np.clip((np.trace(T_d[:3, :3].T @ T_ul_gl[:3, :3]) - 1) / 2, -1, 1)
            dev_r = max(dev_r, float(np.degrees(np.arccos(c))))
            P = Vg / 1000.0 @ T_d[:3, :3].T + T_d[:3, 3]
            dist = surface_distance(meshes[best], P)
            mean_d.append(float(dist.mean()))
            max_d.append(float(dist.max()))
        key = "palm" if fl[0] < 0 else f"chain{fl[0]}/link{fl[1]}"
        report["links"][key] = {
            "graspit_geometry": G.link_geometry_file(*fl), "urdf_link": best,
            "runner_up": sorted(scores.items(), key=lambda kv: kv[1])[1],
            "mesh_mean_mm": round(1000 * max(mean_d), 3), "mesh_max_mm": round(1000 * max(max_d), 3),
            "frame_dev_mm": round(1000 * dev_t, 4), "frame_dev_deg": round(dev_r, 4),
        }
        if max(mean_d) > 1e-3:
            raise SystemExit(f"{robot}: GraspIt {key} does not lie on URDF {best}: mean {1000 * max(mean_d):.2f} mm")
        if dev_t > 0.5e-3 or dev_r > 0.5:
            raise SystemExit(f"{robot}: GraspIt {key} -> {best} is not rigid over DOF values (DOF mapping wrong?)")
        mapping[fl] = (best, T_ul_gl)

    contacts = []
    for c in G.contacts:
        link, T = mapping[(c.finger, c.link)] if c.finger >= 0 else mapping[(-1, 0)]
        p = T[:3, :3] @ (c.location / 1000.0) + T[:3, 3]
        n = T[:3, :3] @ c.normal
        contacts.append({"link": link, "position": p, "normal": n / np.linalg.norm(n), "mu": c.mu, "edges": c.edges,
                         "graspit": (c.finger, c.link, c.location)})
    report["n_contacts"] = len(contacts)
    if not check_only:
        out = cfg.root / hand.config.contacts_file.name
        out.write_text(_to_toml(robot, spec["xml"], G.contacts_file, contacts, report))
        report["written"] = str(out.relative_to(ROOT))
    return report


def _mm_to_m(T: np.ndarray) -> np.ndarray:
    T = T.copy()
    T[:3, 3] /= 1000.0
    return T


def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:.9g}" for x in np.asarray(v).ravel()) + "]"


def _to_toml(robot: str, xml: str, contacts_file: str, contacts: list[dict], report: dict) -> str:
    lines = [
        f"# Virtual contacts of the {robot} hand on URDF links, converted from GraspIt! data by",
        "# scripts/convert_graspit_contacts.py (do not edit by hand; re-run the script).",
        f"# Source: {Path(xml).parent}/{contacts_file} (GraspIt! models, GPL-3.0; see graspit/LICENSE.txt).",
        "# Per contact: URDF link; position (m) and outward unit normal in the URDF link frame; GraspIt sCof (mu);",
        "# GraspIt friction edges (n x 6: e0, e1, 0, 0, 0, e5); the GraspIt finger/link/location (mm) it came from.",
        f'source = "{Path(xml).parent}/{contacts_file}"',
        f'graspit_model = "{xml}"',
        f'converted = "{_dt.date.today().isoformat()}"',
        "",
        "# Checks run by the converter (GraspIt link mesh on the URDF link mesh, rigid over DOF values):",
    ]
    for k, v in report["links"].items():
        lines.append(f"#   {k:14s} {v['graspit_geometry']:28s} -> {v['urdf_link']:24s} mesh mean {v['mesh_mean_mm']:.2f} mm,"
                     f" max {v['mesh_max_mm']:.2f} mm; frame drift {v['frame_dev_mm']:.3f} mm / {v['frame_dev_deg']:.3f} deg")
    for c in contacts:
        f, l, loc = c["graspit"]
        lines += [
            "",
            "[[contact]]",
            f'link = "{c["link"]}"',
            f"position = {_fmt(c['position'])}",
            f"normal = {_fmt(c['normal'])}",
            f"mu = {c['mu']:.6g}",
            f"graspit = {{ finger = {f}, link = {l}, location_mm = {_fmt(loc)} }}",
            "edges = [",
            *[f"  {_fmt(e)}," for e in c["edges"]],
            "]",
        ]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("robots", nargs="*", default=sorted(MODELS))
    ap.add_argument("--check-only", action="store_true", help="verify, do not write")
    a = ap.parse_args()
    for r in a.robots:
        rep = convert(r, check_only=a.check_only)
        print(f"{r}: {rep['n_contacts']} contacts ({rep['graspit_model']})" + (f" -> {rep['written']}" if "written" in rep else ""))
        for k, v in rep["links"].items():
            print(f"  {k:14s} -> {v['urdf_link']:24s} mesh mean {v['mesh_mean_mm']:.2f} max {v['mesh_max_mm']:.2f} mm; "
                  f"frame drift {v['frame_dev_mm']:.3f} mm {v['frame_dev_deg']:.3f} deg; next best {v['runner_up'][0]} "
                  f"({1000 * v['runner_up'][1]:.1f} mm)")


if __name__ == "__main__":
    main()
