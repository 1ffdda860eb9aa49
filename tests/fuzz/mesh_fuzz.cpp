// libFuzzer: the mesh readers (`dnmap eval` reads .ply and .obj ground truth and meshes) on the same bytes,
// as PLY and as OBJ. Bad input must be refused with a dnmap::Error; an accepted mesh must only have
// triangles whose corners are vertices of it.
#include <cstdlib>

#include "dnmap/mesh.hpp"
#include "fuzz_file.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  for (const char* ext : {".ply", ".obj"}) {
    const auto path = dnmap::fuzz::input_file(ext, data, size);
    try {
      const dnmap::TriangleMesh mesh = dnmap::read_mesh(path);
      const auto n = static_cast<long long>(mesh.vertices.size());
      for (const auto& t : mesh.triangles)
        for (int k = 0; k < 3; ++k)
          if (t[k] < 0 || t[k] >= n) std::abort();
    } catch (const dnmap::Error&) {
    }
  }
  return 0;
}
