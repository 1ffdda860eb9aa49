// dnmap mesh: a model file -> a PLY mesh at a chosen resolution, within a chosen box.
#include <cstdio>
#include <iostream>
#include <sstream>

#include "cli_config.hpp"
#include "commands.hpp"
#include "dnmap/baked_map.hpp"
#include "dnmap/mesher.hpp"

namespace dnmap::cli {

namespace {

constexpr const char* kMeshHelp =
    "usage: dnmap mesh MODEL.dnm --out MESH.ply [options]\n"
    "\n"
    "Marching cubes (mesh.method=tetrahedra for marching tetrahedra) on the map's SDF over observed space:\n"
    "the grid refines the leaves (its spacing is the resolution rounded down to divide the leaf), and the\n"
    "cells of every allocated leaf are meshed; pieces with fewer than mesh.min_component_triangles\n"
    "triangles are removed.\n"
    "\n"
    "  --out FILE             output PLY (binary)\n"
    "  --resolution R         grid spacing in metres (default mesh.resolution = 0.1)\n"
    "  --box X0,Y0,Z0,X1,Y1,Z1  mesh only inside this box (default: the bounds of the allocated leaves)\n"
    "  --min-triangles N      remove pieces with fewer triangles (default mesh.min_component_triangles)\n";

Aabb parse_box(const std::string& text) {
  std::vector<double> v;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) v.push_back(parse_double(item, "--box"));
  if (v.size() != 6)
    throw Error("--box needs 6 comma-separated numbers X0,Y0,Z0,X1,Y1,Z1 (got '" + text + "')");
  Aabb box;
  box.min = Vec3f(static_cast<float>(v[0]), static_cast<float>(v[1]), static_cast<float>(v[2]));
  box.max = Vec3f(static_cast<float>(v[3]), static_cast<float>(v[4]), static_cast<float>(v[5]));
  if (box.empty()) throw Error("--box: min must not exceed max in any axis");
  return box;
}

}  // namespace

int cmd_mesh(int argc, const char* const* argv) {
  const Args args(argc, argv, with_config_options({"out", "resolution", "box", "min-triangles"}), {"help"});
  if (args.flag("help")) {
    std::cout << kMeshHelp << kConfigHelp;
    return kExitOk;
  }
  if (args.positional().size() != 1) {
    std::cerr << kMeshHelp;
    return kExitUsage;
  }
  PipelineConfig config = config_from_args(args);
  if (args.has("resolution")) set_config_value(config, "mesh.resolution", args.require("resolution"));
  if (args.has("min-triangles"))
    set_config_value(config, "mesh.min_component_triangles", args.require("min-triangles"));
  if (args.has("box")) config.mesh.box = parse_box(args.require("box"));
  const std::string out = args.require("out");
  const BakedMap map = load_map(args.positional()[0]);
  const TriangleMesh mesh = extract_mesh(map, config.mesh);
  write_ply(out, mesh);
  std::printf("%zu vertices, %zu triangles, %.1f m^2 -> %s\n", mesh.vertices.size(), mesh.triangles.size(),
              mesh.surface_area(), out.c_str());
  return kExitOk;
}

}  // namespace dnmap::cli
