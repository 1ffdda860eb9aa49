// dnmap mesh: a model file -> a PLY mesh at a chosen resolution, within a chosen box.
#include <cstdio>
#include <iostream>
#include <memory>
#include <sstream>

#include "cli_config.hpp"
#include "commands.hpp"
#include "dnmap/baked_map.hpp"
#include "dnmap/mesher.hpp"
#include "dnmap/parse.hpp"

namespace dnmap::cli {

namespace {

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

struct MeshOptions {
  std::string model, out, box;
  std::string resolution;  // empty: mesh.resolution
  int min_triangles = -1;  // -1: mesh.min_component_triangles
  ConfigOptions config;
};

int run_mesh(const MeshOptions& o) {
  PipelineConfig config = config_from_options(o.config);
  if (!o.resolution.empty()) set_config_value(config, "mesh.resolution", o.resolution);
  if (o.min_triangles >= 0)
    set_config_value(config, "mesh.min_component_triangles", std::to_string(o.min_triangles));
  if (!o.box.empty()) config.mesh.box = parse_box(o.box);
  const BakedMap map = load_map(o.model);
  const TriangleMesh mesh = extract_mesh(map, config.mesh);
  write_ply(o.out, mesh);
  std::printf("%zu vertices, %zu triangles, %.1f m^2 -> %s\n", mesh.vertices.size(), mesh.triangles.size(),
              mesh.surface_area(), o.out.c_str());
  return kExitOk;
}

}  // namespace

void add_mesh_command(CLI::App& app, Action& action) {
  auto o = std::make_shared<MeshOptions>();
  auto* sub = app.add_subcommand("mesh", "extract a PLY mesh from a model file (--resolution, --box)");
  sub->footer(
      "Marching cubes (mesh.method=tetrahedra for marching tetrahedra) on the map's SDF over observed "
      "space:\n"
      "the grid refines the leaves (its spacing is the resolution rounded down to divide the leaf), and the\n"
      "cells of every allocated leaf are meshed; pieces with fewer than mesh.min_component_triangles\n"
      "triangles are removed.");
  sub->add_option("model", o->model, "the model file")->required()->type_name("MODEL.dnm");
  sub->add_option("-o,--out", o->out, "output PLY (binary)")->required()->type_name("FILE");
  sub->add_option("-r,--resolution", o->resolution, "grid spacing in metres (default mesh.resolution = 0.1)")
      ->type_name("M")
      ->check(CLI::PositiveNumber);
  sub->add_option("--box", o->box, "mesh only inside this box (default: the bounds of the allocated leaves)")
      ->type_name("X0,Y0,Z0,X1,Y1,Z1");
  sub->add_option("--min-triangles", o->min_triangles,
                  "remove pieces with fewer triangles (default mesh.min_component_triangles)")
      ->type_name("N")
      ->check(CLI::NonNegativeNumber)
      ->default_str("");  // the sentinel is not a value to show
  add_config_options(*sub, o->config);
  on_selected(*sub, action, [o] { return run_mesh(*o); });
}

}  // namespace dnmap::cli
