"""The `site` commands: `import` (a map_server map and a Nav2 route graph, or one derived from the map alone →
a family file that `scenarios generate --family` reads, and a preview picture to judge it by)."""

from __future__ import annotations

import argparse
import shlex
import sys

from memoguard.sim.geometry.derive_config import DERIVE_FLAGS, DeriveConfig


def cmd_site_import(args: argparse.Namespace) -> None:
    from memoguard.atomic import check_output_file
    from memoguard.sim.sites.importer import Roles, import_site
    roles = Roles(base=args.base, charger=args.charger, targets=_ids(args.targets), alternates=_ids(args.alternates))
    derive = DeriveConfig(**{field: getattr(args, field) for _, field, *_ in DERIVE_FLAGS
                             if getattr(args, field) is not None})
    if args.preview is not None:
        check_output_file(args.preview, "--preview")
    site = import_site(args.map, args.graph, args.out, roles, args.name, derive=derive, write_graph=args.write_graph)
    if args.preview is not None:
        from memoguard.viz.site_preview import write_preview
        write_preview(site, args.preview)
    for warning in site.warnings:
        print(f"memoguard: warning: {warning}", file=sys.stderr)
    for choice in site.choices:
        print(choice)
    out = shlex.quote(str(site.out))
    print(f"site {site.name}: {site.nodes} nodes, {site.corridors} corridors → {site.out}")
    for what, path in (("route graph", args.write_graph), ("preview", args.preview)):
        if path is not None:
            print(f"{what} → {path}")
    print(f"next: memoguard scenarios generate --family {out} --out scenarios_{site.name.lower()}")


def _ids(text: str | None) -> tuple[str, ...]:
    """`ID,ID,...` as its ids (empty entries left out)."""
    return tuple(t.strip() for t in text.split(",") if t.strip()) if text else ()


def add_commands(sub) -> None:
    """`site import` under the top-level sub-commands `sub`."""
    site = sub.add_parser("site", help="import a real site (ROS map + Nav2 route graph) as a family file") \
        .add_subparsers(dest="site_command", required=True)
    p = site.add_parser("import", help="a map_server map and a Nav2 Route Server graph (or one derived from the map) "
                                       "→ a family file (TOML)")
    p.add_argument("map", metavar="MAP.yaml", help="the map_server map (YAML beside its PGM or PNG image)")
    p.add_argument("--graph", metavar="ROUTE.geojson",
                   help="the Nav2 Route Server graph (GeoJSON) of the waypoints and corridors (default: one derived "
                        "from the map: rooms, junctions, dead ends and waypoints on the free space's skeleton)")
    p.add_argument("--out", required=True, metavar="SITE.toml", help="the family file to write (required)")
    p.add_argument("--write-graph", metavar="FILE", help="without --graph: write the derived graph as Route Server "
                                                         "GeoJSON (edit it, then import it with --graph; default: "
                                                         "not written)")
    p.add_argument("--preview", metavar="PNG", help="draw the map, lanes, nodes and roles to this PNG "
                                                                 "(default: none drawn)")
    defaults = DeriveConfig()
    for flag, field, metavar, text in DERIVE_FLAGS:
        default = getattr(defaults, field)
        p.add_argument(flag, dest=field, type=float, metavar=metavar,
                       help=f"without --graph: {text}" + ("" if default is None else f" (default {default:g})"))
    p.add_argument("--base", metavar="ID", help="the node (id or name) missions start from, renamed Base "
                                                "(default: metadata.memoguard_role, else the lowest id)")
    p.add_argument("--charger", metavar="ID", help="the charging node, renamed Safe_WP (default: "
                                                   "metadata.memoguard_role, else the most central node)")
    p.add_argument("--targets", metavar="ID,...", help="inspection targets (default: metadata.memoguard_role, else "
                                                       "the 3 farthest from Base whose missions fit a battery)")
    p.add_argument("--alternates", metavar="ID,...", help="alternate viewpoints (default: metadata.memoguard_role, "
                                                          "else the targets' neighbours)")
    p.add_argument("--name", help="the family's name (its class; default: from the map's file name)")
    p.set_defaults(func=cmd_site_import)
