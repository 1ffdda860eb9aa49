#include "dnmap/mesh.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

namespace dnmap {
namespace {

std::filesystem::path temp_file(const std::string& name) {
  return std::filesystem::temp_directory_path() /
         ("dnmap_mesh_test_" + std::to_string(::getpid()) + "_" + name);
}

TriangleMesh unit_tetrahedron() {
  TriangleMesh m;
  m.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  m.triangles = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
  return m;
}

TEST(Mesh, BinaryPlyRoundTrip) {
  const auto path = temp_file("rt.ply");
  const TriangleMesh m = unit_tetrahedron();
  write_ply(path, m);
  const TriangleMesh r = read_mesh(path);
  ASSERT_EQ(r.vertices.size(), 4u);
  ASSERT_EQ(r.triangles.size(), 4u);
  for (size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(r.vertices[i], m.vertices[i]);
    EXPECT_EQ(r.triangles[i], m.triangles[i]);
  }
  // Area of the tetrahedron: three right triangles of 0.5 and one equilateral of side sqrt(2).
  EXPECT_NEAR(r.surface_area(), 1.5 + std::sqrt(3.0) / 2.0, 1e-6);
  std::filesystem::remove(path);
}

TEST(Mesh, AsciiPlyWithQuadsAndDoubles) {
  const auto path = temp_file("quad.ply");
  std::ofstream(path) << "ply\nformat ascii 1.0\nelement vertex 4\nproperty double x\nproperty double y\n"
                         "property double z\nproperty uchar red\nelement face 1\n"
                         "property list uchar int vertex_indices\nend_header\n"
                         "0 0 0 1\n1 0 0 2\n1 1 0 3\n0 1 0 4\n4 0 1 2 3\n";
  const TriangleMesh r = read_mesh(path);
  ASSERT_EQ(r.vertices.size(), 4u);
  ASSERT_EQ(r.triangles.size(), 2u);  // the quad is fan-triangulated
  EXPECT_NEAR(r.surface_area(), 1.0, 1e-9);
  std::filesystem::remove(path);
}

TEST(Mesh, ObjWithNegativeAndSlashedIndices) {
  const auto path = temp_file("m.obj");
  std::ofstream(path) << "# comment\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\nf -3 -2 -1\n";
  const TriangleMesh r = read_mesh(path);
  ASSERT_EQ(r.triangles.size(), 2u);
  EXPECT_EQ(r.triangles[1], Eigen::Vector3i(0, 1, 2));
  std::filesystem::remove(path);
}

TEST(Mesh, RejectsTruncatedAndOutOfRange) {
  const auto path = temp_file("bad.ply");
  write_ply(path, unit_tetrahedron());
  const auto size = std::filesystem::file_size(path);
  std::filesystem::resize_file(path, size - 7);
  EXPECT_THROW(read_mesh(path), Error);

  std::ofstream(path, std::ios::trunc)
      << "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n"
         "property float y\nproperty float z\nelement face 1\n"
         "property list uchar int vertex_indices\nend_header\n0 0 0\n3 0 1 2\n";
  EXPECT_THROW(read_mesh(path), Error);
  EXPECT_THROW(read_mesh(temp_file("missing.ply")), Error);
  EXPECT_THROW(read_mesh(temp_file("x.stl")), Error);
  std::filesystem::remove(path);
}

// Found by fuzzing (dnmap_fuzz_mesh): a PLY face index beyond int (4e9 as uint, 1e30 as float) was
// converted to int, which is undefined; now it is refused, naming the file, before the conversion.
TEST(Mesh, PlyIndicesAndCountsOutOfIntAreRefused) {
  const auto path = temp_file("range.ply");
  const std::string head =
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n";
  for (const std::string& face :
       {std::string("element face 1\nproperty list uchar uint vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n"
                    "3 0 1 4026531840\n"),
        std::string("element face 1\nproperty list uchar float vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n"
                    "3 0 1 1e30\n")}) {
    std::ofstream(path, std::ios::trunc) << head << face;
    try {
      read_mesh(path);
      ADD_FAILURE() << "accepted: " << face;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(path.filename().string()), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("has an index out of range"), std::string::npos) << e.what();
    }
  }
  std::ofstream(path, std::ios::trunc) << head
                                       << "element face 1\nproperty list uchar uint vertex_indices\nend_header\n"
                                          "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
  EXPECT_EQ(read_mesh(path).triangles.size(), 1u);
  std::filesystem::remove(path);
}

}  // namespace
}  // namespace dnmap
