#include "dnmap/sim/city.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>

#include "dnmap/sim/mesh_builder.hpp"
#include "dnmap/random.hpp"

namespace dnmap {
namespace {

using Vec2f = Eigen::Vector2f;

// The scene's random choices, drawn from one SplitMix64 stream so that a seed gives the same city on
// any platform and standard library.
class SceneRng {
 public:
  explicit SceneRng(uint64_t seed) : gen_(SplitMix64::stream(seed, 0)) {}
  float uniform(float lo, float hi) { return lo + (hi - lo) * gen_.uniform(); }
  int integer(int lo, int hi) {
    return lo + static_cast<int>(gen_.next() % static_cast<uint64_t>(hi - lo + 1));
  }
  bool chance(double p) { return gen_.uniform_double() < p; }

 private:
  SplitMix64 gen_;
};

struct Rect {
  float x0, y0, x1, y1;
  float w() const { return x1 - x0; }
  float h() const { return y1 - y0; }
};

// A recessed rectangle in a wall (window, door, shop front), in facade coordinates.
struct Opening {
  float s0, s1, z0, z1, depth;
};

// A straight wall seen from outside: s runs along it, z up, depth into the building.
class Facade {
 public:
  Facade(const Vec2f& p0, const Vec2f& p1) : p0_(p0), length_((p1 - p0).norm()) {
    dir_ = (p1 - p0) / length_;
    out_ = Vec2f(dir_.y(), -dir_.x());  // right of the direction: outward for a counter-clockwise outline
  }
  float length() const { return length_; }
  Vec3f at(float s, float z, float depth) const {
    const Vec2f p = p0_ + dir_ * s - out_ * depth;
    return {p.x(), p.y(), z};
  }
  Vec3f outward() const { return {out_.x(), out_.y(), 0.0f}; }
  Vec3f along() const { return {dir_.x(), dir_.y(), 0.0f}; }

  // Wall from z0 to z1 with the openings cut out and their reveals (Opening rectangles must not overlap).
  void wall(MeshBuilder& mb, float z0, float z1, const std::vector<Opening>& openings) const {
    std::vector<float> breaks = {z0, z1};
    for (const auto& o : openings) breaks.insert(breaks.end(), {o.z0, o.z1});
    std::sort(breaks.begin(), breaks.end());
    breaks.erase(std::unique(breaks.begin(), breaks.end()), breaks.end());
    for (size_t k = 0; k + 1 < breaks.size(); ++k) {
      const float za = breaks[k], zb = breaks[k + 1];
      if (za < z0 || zb > z1) continue;
      std::vector<std::pair<float, float>> holes;
      for (const auto& o : openings)
        if (o.z0 <= za && o.z1 >= zb) holes.emplace_back(o.s0, o.s1);
      std::sort(holes.begin(), holes.end());
      float s = 0.0f;
      for (const auto& [h0, h1] : holes) {
        if (h0 > s) mb.quad(at(s, za, 0), at(h0, za, 0), at(h0, zb, 0), at(s, zb, 0), outward());
        s = std::max(s, h1);
      }
      if (s < length_) mb.quad(at(s, za, 0), at(length_, za, 0), at(length_, zb, 0), at(s, zb, 0), outward());
    }
    for (const auto& o : openings) {
      const float d = o.depth;
      mb.quad(at(o.s0, o.z0, 0), at(o.s1, o.z0, 0), at(o.s1, o.z0, d), at(o.s0, o.z0, d), Vec3f::UnitZ());
      mb.quad(at(o.s0, o.z1, 0), at(o.s1, o.z1, 0), at(o.s1, o.z1, d), at(o.s0, o.z1, d), -Vec3f::UnitZ());
      mb.quad(at(o.s0, o.z0, 0), at(o.s0, o.z0, d), at(o.s0, o.z1, d), at(o.s0, o.z1, 0), along());
      mb.quad(at(o.s1, o.z0, 0), at(o.s1, o.z0, d), at(o.s1, o.z1, d), at(o.s1, o.z1, 0), -along());
      mb.quad(at(o.s0, o.z0, d), at(o.s1, o.z0, d), at(o.s1, o.z1, d), at(o.s0, o.z1, d), outward());
    }
  }

  // A box in facade coordinates; negative depth protrudes. Face bits: X = s, Y = depth, Z = z.
  void box(MeshBuilder& mb, float s0, float s1, float z0, float z1, float d0, float d1,
           uint8_t faces = kAllFaces) const {
    std::array<Vec3f, 8> c;
    for (int i = 0; i < 8; ++i) c[i] = at(i & 1 ? s1 : s0, i & 4 ? z1 : z0, i & 2 ? d1 : d0);
    mb.hexahedron(c, faces);
  }

 private:
  Vec2f p0_, dir_, out_;
  float length_;
};

struct Footprint {
  std::vector<Vec2f> outline;  // counter-clockwise seen from above
  std::vector<Rect> cover;     // disjoint rectangles whose union is the footprint (for the roof)
};

Footprint rectangle_footprint(const Rect& r) {
  return {{{r.x0, r.y0}, {r.x1, r.y0}, {r.x1, r.y1}, {r.x0, r.y1}}, {r}};
}

// The rectangle minus the corner rectangle of size cw x ch at corner (cx, cy) (0: min side, 1: max side).
Footprint l_footprint(const Rect& r, int cx, int cy, float cw, float ch) {
  // Build for the corner (max x, max y) removed, then mirror into place.
  const float W = r.w(), H = r.h();
  std::vector<Vec2f> local = {{0, 0}, {W, 0}, {W, H - ch}, {W - cw, H - ch}, {W - cw, H}, {0, H}};
  std::vector<Rect> cover_local = {{0, 0, W, H - ch}, {0, H - ch, W - cw, H}};
  auto place = [&](const Vec2f& p) {
    return Vec2f(r.x0 + (cx ? p.x() : W - p.x()), r.y0 + (cy ? p.y() : H - p.y()));
  };
  Footprint f;
  for (const auto& p : local) f.outline.push_back(place(p));
  if (cx != cy) std::reverse(f.outline.begin(), f.outline.end());  // one mirror flips the winding
  for (const auto& c : cover_local) {
    const Vec2f a = place({c.x0, c.y0}), b = place({c.x1, c.y1});
    f.cover.push_back(
        {std::min(a.x(), b.x()), std::min(a.y(), b.y()), std::max(a.x(), b.x()), std::max(a.y(), b.y())});
  }
  return f;
}

class CityGenerator {
 public:
  CityGenerator(const CityConfig& config, City& city)
      : cfg_(config), city_(city), rng_(config.seed), mb_(city.mesh, static_cast<float>(config.max_edge)) {}

  void run() {
    layout();
    ground();
    for (int j = 0; j < cfg_.blocks_y; ++j)
      for (int i = 0; i < cfg_.blocks_x; ++i) block(i, j);
    outer_verge();
    parked_cars();
    city_.bounds = city_.mesh.bounds();
  }

 private:
  // Interval edges along one axis: verge, road, block, road, ..., road, verge.
  void layout() {
    const double p = cfg_.pitch(), r = cfg_.road_width / 2.0;
    const int nx = cfg_.blocks_x + 1, ny = cfg_.blocks_y + 1;
    for (int i = 0; i < nx; ++i) city_.streets.x_streets.push_back((i - cfg_.blocks_x / 2.0) * p);
    for (int j = 0; j < ny; ++j) city_.streets.y_streets.push_back((j - cfg_.blocks_y / 2.0) * p);
    city_.streets.road_width = cfg_.road_width;
    const double verge = cfg_.sidewalk_width + cfg_.margin;
    auto edges = [&](const std::vector<double>& streets) {
      std::vector<float> e = {static_cast<float>(streets.front() - r - verge)};
      for (double s : streets) e.insert(e.end(), {static_cast<float>(s - r), static_cast<float>(s + r)});
      e.push_back(static_cast<float>(streets.back() + r + verge));
      return e;
    };
    xe_ = edges(city_.streets.x_streets);
    ye_ = edges(city_.streets.y_streets);
  }

  int cells_x() const { return static_cast<int>(xe_.size()) - 1; }
  int cells_y() const { return static_cast<int>(ye_.size()) - 1; }
  bool is_road(int a, int b) const {
    if (a <= 0 || b <= 0 || a >= cells_x() - 1 || b >= cells_y() - 1) return false;  // verge
    return (a % 2 == 1) || (b % 2 == 1);
  }
  Rect cell(int a, int b) const { return {xe_[a], ye_[b], xe_[a + 1], ye_[b + 1]}; }

  // Road at z = 0; land (blocks, verge) raised by the kerb, with kerb faces towards the road.
  void ground() {
    const float k = static_cast<float>(cfg_.kerb_height);
    for (int b = 0; b < cells_y(); ++b) {
      for (int a = 0; a < cells_x(); ++a) {
        const Rect c = cell(a, b);
        if (is_road(a, b)) {
          mb_.quad({c.x0, c.y0, 0}, {c.x1, c.y0, 0}, {c.x1, c.y1, 0}, {c.x0, c.y1, 0}, Vec3f::UnitZ());
          continue;
        }
        mb_.quad({c.x0, c.y0, k}, {c.x1, c.y0, k}, {c.x1, c.y1, k}, {c.x0, c.y1, k}, Vec3f::UnitZ());
        auto side = [&](int na, int nb) {
          return na < 0 || nb < 0 || na >= cells_x() || nb >= cells_y() || is_road(na, nb);
        };
        if (side(a - 1, b))
          mb_.quad({c.x0, c.y0, 0}, {c.x0, c.y1, 0}, {c.x0, c.y1, k}, {c.x0, c.y0, k}, -Vec3f::UnitX());
        if (side(a + 1, b))
          mb_.quad({c.x1, c.y0, 0}, {c.x1, c.y1, 0}, {c.x1, c.y1, k}, {c.x1, c.y0, k}, Vec3f::UnitX());
        if (side(a, b - 1))
          mb_.quad({c.x0, c.y0, 0}, {c.x1, c.y0, 0}, {c.x1, c.y0, k}, {c.x0, c.y0, k}, -Vec3f::UnitY());
        if (side(a, b + 1))
          mb_.quad({c.x0, c.y1, 0}, {c.x1, c.y1, 0}, {c.x1, c.y1, k}, {c.x0, c.y1, k}, Vec3f::UnitY());
      }
    }
  }

  void block(int i, int j) {
    const Rect c = cell(2 * i + 2, 2 * j + 2);  // block including its sidewalks
    const float sw = static_cast<float>(cfg_.sidewalk_width);
    const Rect lot{c.x0 + sw, c.y0 + sw, c.x1 - sw, c.y1 - sw};
    const bool park = rng_.chance(cfg_.park_fraction);
    if (park)
      park_lot(lot);
    else
      building_lot(lot);
    // Street furniture along the four kerbs of this block, facing the road.
    sidewalk(Vec2f(c.x0, c.y0), Vec2f(c.x1, c.y0), sw);
    sidewalk(Vec2f(c.x1, c.y0), Vec2f(c.x1, c.y1), sw);
    sidewalk(Vec2f(c.x1, c.y1), Vec2f(c.x0, c.y1), sw);
    sidewalk(Vec2f(c.x0, c.y1), Vec2f(c.x0, c.y0), sw);
    for (const Vec2f& corner : {Vec2f(c.x0, c.y0), Vec2f(c.x1, c.y0), Vec2f(c.x1, c.y1), Vec2f(c.x0, c.y1)}) {
      if (!rng_.chance(0.5)) continue;
      const Vec2f inward = (Vec2f((c.x0 + c.x1) / 2, (c.y0 + c.y1) / 2) - corner).cwiseSign();
      sign_post(corner + 0.7f * inward, rng_.uniform(0.0f, 2.0f * std::numbers::pi_v<float>));
    }
  }

  // Furniture slots along a kerb from a to b (the block lies to the left of a->b).
  void sidewalk(const Vec2f& a, const Vec2f& b, float width) {
    const Vec2f d = (b - a).normalized(), left(-d.y(), d.x());
    const float len = (b - a).norm(), spacing = static_cast<float>(cfg_.furniture_spacing);
    const float kerb_z = static_cast<float>(cfg_.kerb_height);
    for (float s = width + 2.0f; s < len - width - 2.0f; s += spacing) {
      const float at = s + rng_.uniform(-1.0f, 1.0f);
      const Vec2f p = a + d * at + left * 0.7f;
      const float roll = rng_.uniform(0.0f, 1.0f);
      if (roll < 0.45f) {
        tree(p, kerb_z);
      } else if (roll < 0.65f) {
        street_light(p, -left, kerb_z);
      } else if (roll < 0.72f) {
        sign_post(p, std::atan2(-left.y(), -left.x()));
      } else if (roll < 0.8f) {
        bollards(p, d, kerb_z);
      }
    }
  }

  void tree(const Vec2f& p, float z) {
    const float trunk_h = rng_.uniform(2.2f, 3.5f), trunk_r = rng_.uniform(0.1f, 0.2f);
    mb_.cylinder({p.x(), p.y(), z}, {p.x(), p.y(), z + trunk_h + 0.4f}, trunk_r, 7);
    if (rng_.chance(0.7)) {
      const float rh = rng_.uniform(1.2f, 2.0f), rv = rng_.uniform(1.2f, 2.4f);
      mb_.ellipsoid({p.x(), p.y(), z + trunk_h + rv * 0.8f}, {rh, rh, rv}, 2);
    } else {
      mb_.cone({p.x(), p.y(), z + trunk_h}, rng_.uniform(1.0f, 1.8f), rng_.uniform(3.0f, 5.5f), 9);
    }
  }

  // A pole with an arm reaching over the road and a lamp head; `towards_road` is a unit 2D vector.
  void street_light(const Vec2f& p, const Vec2f& towards_road, float z) {
    const float h = rng_.uniform(5.5f, 8.0f), arm = rng_.uniform(1.0f, 2.0f);
    mb_.cylinder({p.x(), p.y(), z}, {p.x(), p.y(), z + h}, 0.09f, 8);
    const Vec2f end = p + towards_road * arm;
    mb_.cylinder({p.x(), p.y(), z + h - 0.1f}, {end.x(), end.y(), z + h - 0.1f}, 0.05f, 6);
    const Vec3f lamp(end.x(), end.y(), z + h - 0.25f);
    mb_.box(lamp - Vec3f(0.3f, 0.3f, 0.1f), lamp + Vec3f(0.3f, 0.3f, 0.1f));
  }

  // A thin post with a square sign plate turned by `yaw`.
  void sign_post(const Vec2f& p, float yaw) {
    const float z = static_cast<float>(cfg_.kerb_height), h = rng_.uniform(2.2f, 2.8f);
    mb_.cylinder({p.x(), p.y(), z}, {p.x(), p.y(), z + h}, 0.035f, 6);
    Eigen::Isometry3f t = Eigen::Isometry3f::Identity();
    t.translate(Vec3f(p.x(), p.y(), z + h - 0.35f));
    t.rotate(Eigen::AngleAxisf(yaw, Vec3f::UnitZ()));
    mb_.set_transform(t);
    mb_.box({0.04f, -0.3f, -0.3f}, {0.07f, 0.3f, 0.3f});
    mb_.reset_transform();
  }

  void bollards(const Vec2f& p, const Vec2f& along, float z) {
    for (float off : {-0.8f, 0.0f, 0.8f}) {
      const Vec2f q = p + along * off;
      mb_.cylinder({q.x(), q.y(), z}, {q.x(), q.y(), z + 0.9f}, 0.08f, 8);
    }
  }

  void park_lot(const Rect& lot) {
    const float z = static_cast<float>(cfg_.kerb_height);
    // Fence along the lot edge with a gate in the middle of each side.
    const std::array<Vec2f, 4> corners = {Vec2f(lot.x0, lot.y0), Vec2f(lot.x1, lot.y0), Vec2f(lot.x1, lot.y1),
                                          Vec2f(lot.x0, lot.y1)};
    for (int k = 0; k < 4; ++k) {
      const Vec2f a = corners[k], b = corners[(k + 1) % 4];
      const Vec2f mid = (a + b) / 2, d = (b - a).normalized();
      fence(a, mid - d * 1.5f, z);
      fence(mid + d * 1.5f, b, z);
    }
    // Trees on a jittered grid, benches along the paths.
    for (float y = lot.y0 + 4.0f; y < lot.y1 - 3.0f; y += 6.5f) {
      for (float x = lot.x0 + 4.0f; x < lot.x1 - 3.0f; x += 6.5f) {
        const Vec2f p(x + rng_.uniform(-1.5f, 1.5f), y + rng_.uniform(-1.5f, 1.5f));
        if (rng_.chance(0.75))
          tree(p, z);
        else if (rng_.chance(0.5))
          bench(p, rng_.chance(0.5) ? 0.0f : std::numbers::pi_v<float> / 2, z);
      }
    }
  }

  // Posts every 2.5 m joined by two rails: the thin structures a fine map should keep.
  void fence(const Vec2f& a, const Vec2f& b, float z) {
    const float len = (b - a).norm();
    if (len < 0.5f) return;
    const Facade f(a, b);
    const int posts = std::max(1, static_cast<int>(std::ceil(len / 2.5f)));
    for (int i = 0; i <= posts; ++i) {
      const float s = std::min(len - 0.04f, std::max(0.0f, len * i / posts - 0.04f));
      f.box(mb_, s, s + 0.08f, z, z + 1.2f, -0.04f, 0.04f, kAllFaces & ~kFaceMinZ);
    }
    for (float h : {0.45f, 1.05f}) f.box(mb_, 0.0f, len, z + h, z + h + 0.05f, -0.02f, 0.02f);
  }

  void bench(const Vec2f& p, float yaw, float z) {
    Eigen::Isometry3f t = Eigen::Isometry3f::Identity();
    t.translate(Vec3f(p.x(), p.y(), z));
    t.rotate(Eigen::AngleAxisf(yaw, Vec3f::UnitZ()));
    mb_.set_transform(t);
    mb_.box({-0.9f, -0.25f, 0.42f}, {0.9f, 0.25f, 0.48f});
    mb_.box({-0.9f, 0.2f, 0.48f}, {0.9f, 0.25f, 0.9f});
    for (float x : {-0.8f, 0.7f})
      mb_.box({x, -0.22f, 0.0f}, {x + 0.1f, 0.22f, 0.42f}, kAllFaces & ~(kFaceMinZ | kFaceMaxZ));
    mb_.reset_transform();
  }

  // Split the lot into 1-3 x 1-2 parcels (every parcel touches a street) and build on each.
  void building_lot(const Rect& lot) {
    const bool split_x_first = rng_.chance(0.5);
    const int na = rng_.integer(1, 3), nb = rng_.integer(1, 2);
    auto cuts = [&](float lo, float hi, int n) {
      std::vector<float> c = {lo};
      for (int k = 1; k < n; ++k) c.push_back(lo + (hi - lo) * (k + rng_.uniform(-0.2f, 0.2f)) / n);
      c.push_back(hi);
      return c;
    };
    const auto xs = cuts(lot.x0, lot.x1, split_x_first ? na : nb);
    const auto ys = cuts(lot.y0, lot.y1, split_x_first ? nb : na);
    for (size_t j = 0; j + 1 < ys.size(); ++j) {
      for (size_t i = 0; i + 1 < xs.size(); ++i) {
        const Rect parcel{xs[i], ys[j], xs[i + 1], ys[j + 1]};
        // Sides on the lot boundary face a street: -x, +x, -y, +y.
        const std::array<bool, 4> street = {i == 0, i + 2 == xs.size(), j == 0, j + 2 == ys.size()};
        building(parcel, street);
      }
    }
  }

  void building(const Rect& parcel, const std::array<bool, 4>& street) {
    const float z0 = static_cast<float>(cfg_.kerb_height), fh = static_cast<float>(cfg_.floor_height);
    std::array<float, 4> inset;
    for (int k = 0; k < 4; ++k) inset[k] = street[k] ? rng_.uniform(0.0f, 2.5f) : rng_.uniform(0.6f, 2.0f);
    const Rect r{parcel.x0 + inset[0], parcel.y0 + inset[2], parcel.x1 - inset[1], parcel.y1 - inset[3]};
    if (r.w() < 5.0f || r.h() < 5.0f) return;
    // Front-yard fence where the building stands back from the street.
    const std::array<std::pair<Vec2f, Vec2f>, 4> parcel_edges = {
        std::pair{Vec2f(parcel.x0, parcel.y1), Vec2f(parcel.x0, parcel.y0)},
        std::pair{Vec2f(parcel.x1, parcel.y0), Vec2f(parcel.x1, parcel.y1)},
        std::pair{Vec2f(parcel.x0, parcel.y0), Vec2f(parcel.x1, parcel.y0)},
        std::pair{Vec2f(parcel.x1, parcel.y1), Vec2f(parcel.x0, parcel.y1)}};
    for (int k = 0; k < 4; ++k)
      if (street[k] && inset[k] > 1.5f && rng_.chance(0.4))
        fence(parcel_edges[k].first, parcel_edges[k].second, z0);

    Footprint fp = rectangle_footprint(r);
    if (r.w() > 12.0f && r.h() > 12.0f && rng_.chance(0.35)) {
      // Cut the L from a corner away from the streets where there is one.
      int cx = street[0] ? 1 : (street[1] ? 0 : rng_.integer(0, 1));
      int cy = street[2] ? 1 : (street[3] ? 0 : rng_.integer(0, 1));
      fp = l_footprint(r, cx, cy, r.w() * rng_.uniform(0.35f, 0.6f), r.h() * rng_.uniform(0.35f, 0.6f));
    }
    const int floors = rng_.integer(cfg_.min_floors, cfg_.max_floors);
    const bool penthouse =
        floors >= 4 && fp.cover.size() == 1 && r.w() > 14.0f && r.h() > 14.0f && rng_.chance(0.3);
    const int main_floors = penthouse ? floors - rng_.integer(1, 2) : floors;

    Style st;
    st.bay = rng_.uniform(2.4f, 3.6f);
    st.window_w = st.bay * rng_.uniform(0.4f, 0.62f);
    st.window_h = rng_.uniform(1.3f, 1.8f);
    st.depth = rng_.uniform(0.12f, 0.3f);
    st.balconies = rng_.chance(0.45) ? rng_.uniform(0.3f, 0.8f) : 0.0f;
    st.shop = rng_.chance(0.4);
    st.ledges = rng_.chance(0.5);
    st.string_course = st.balconies == 0.0f && rng_.chance(0.4);
    st.mullions = rng_.chance(0.5);
    const bool gable = !penthouse && fp.cover.size() == 1 && main_floors <= 4 && rng_.chance(0.3);
    const float top = z0 + main_floors * fh;

    // The longest street-facing edge gets the entrance.
    int entrance_edge = -1;
    float longest = 0.0f;
    const size_t n = fp.outline.size();
    for (size_t e = 0; e < n; ++e) {
      const Vec2f a = fp.outline[e], b = fp.outline[(e + 1) % n];
      if (faces_street(a, b, parcel, street) && (b - a).norm() > longest) {
        longest = (b - a).norm();
        entrance_edge = static_cast<int>(e);
      }
    }
    for (size_t e = 0; e < n; ++e) {
      const Vec2f a = fp.outline[e], b = fp.outline[(e + 1) % n];
      facade(Facade(a, b), z0, main_floors, st, faces_street(a, b, parcel, street),
             static_cast<int>(e) == entrance_edge);
    }
    if (gable) {
      gable_roof(r, top);
      return;
    }
    for (const Rect& c : fp.cover)
      mb_.quad({c.x0, c.y0, top}, {c.x1, c.y0, top}, {c.x1, c.y1, top}, {c.x0, c.y1, top}, Vec3f::UnitZ());
    if (rng_.chance(0.7) || penthouse) {
      const float ph = rng_.uniform(0.5f, 1.0f);
      for (size_t e = 0; e < n; ++e) {
        const Facade f(fp.outline[e], fp.outline[(e + 1) % n]);
        f.box(mb_, 0.0f, f.length(), top, top + ph, 0.0f, 0.25f, kAllFaces & ~kFaceMinZ);
      }
    }
    if (penthouse) {
      const float in = rng_.uniform(2.0f, 3.5f);
      const Rect pr{r.x0 + in, r.y0 + in, r.x1 - in, r.y1 - in};
      const Footprint pf = rectangle_footprint(pr);
      Style ps = st;
      ps.balconies = 0.0f;
      ps.shop = false;
      ps.string_course = false;
      for (size_t e = 0; e < 4; ++e)
        facade(Facade(pf.outline[e], pf.outline[(e + 1) % 4]), top, floors - main_floors, ps, false, false);
      const float ptop = top + (floors - main_floors) * fh;
      mb_.quad({pr.x0, pr.y0, ptop}, {pr.x1, pr.y0, ptop}, {pr.x1, pr.y1, ptop}, {pr.x0, pr.y1, ptop},
               Vec3f::UnitZ());
    }
    if (rng_.chance(0.4)) {
      // Rooftop plant room: a box somewhere on the largest roof rectangle.
      const Rect& c = fp.cover.front();
      const float w = std::min(4.0f, c.w() * 0.3f), h = std::min(3.0f, c.h() * 0.3f);
      const float x = rng_.uniform(c.x0 + 1.0f, c.x1 - 1.0f - w),
                  y = rng_.uniform(c.y0 + 1.0f, c.y1 - 1.0f - h);
      if (!penthouse)
        mb_.box({x, y, top}, {x + w, y + h, top + rng_.uniform(1.5f, 2.8f)}, kAllFaces & ~kFaceMinZ);
    }
  }

  // A pitched roof with its ridge along the longer side of the rectangle, closing the walls at z = top.
  void gable_roof(const Rect& r, float top) {
    const bool along_x = r.w() >= r.h();
    const float half = (along_x ? r.h() : r.w()) / 2, rise = half * rng_.uniform(0.45f, 0.8f), z = top + rise;
    // Work in a frame where the ridge runs along u; (u, v) -> world.
    auto P = [&](float u, float v, float h) { return along_x ? Vec3f(u, v, h) : Vec3f(v, u, h); };
    const float u0 = along_x ? r.x0 : r.y0, u1 = along_x ? r.x1 : r.y1;
    const float v0 = along_x ? r.y0 : r.x0, v1 = along_x ? r.y1 : r.x1, vm = (v0 + v1) / 2;
    const Vec3f up_lo = P(0, -rise, half).normalized(), up_hi = P(0, rise, half).normalized();
    mb_.quad(P(u0, v0, top), P(u1, v0, top), P(u1, vm, z), P(u0, vm, z), up_lo);
    mb_.quad(P(u0, v1, top), P(u1, v1, top), P(u1, vm, z), P(u0, vm, z), up_hi);
    mb_.triangle(P(u0, v0, top), P(u0, v1, top), P(u0, vm, z), P(-1, 0, 0));
    mb_.triangle(P(u1, v0, top), P(u1, v1, top), P(u1, vm, z), P(1, 0, 0));
  }

  struct Style {
    float bay, window_w, window_h, depth, balconies;
    bool shop, ledges, string_course, mullions;
  };

  // Whether the outline edge a->b lies on a parcel side that faces a street.
  static bool faces_street(const Vec2f& a, const Vec2f& b, const Rect& parcel,
                           const std::array<bool, 4>& street) {
    const Vec2f m = (a + b) / 2;
    const bool vertical = std::abs(a.x() - b.x()) < 1e-4f;
    // Distance of the edge from each parcel side; the edge faces the side it is nearest and parallel to.
    if (vertical) return (street[0] && m.x() - parcel.x0 < 3.0f) || (street[1] && parcel.x1 - m.x() < 3.0f);
    return (street[2] && m.y() - parcel.y0 < 3.0f) || (street[3] && parcel.y1 - m.y() < 3.0f);
  }

  // One facade of `floors` storeys: bays of recessed windows, balconies and shop fronts on street sides.
  void facade(const Facade& f, float z0, int floors, const Style& st, bool street_side, bool entrance) {
    const float fh = static_cast<float>(cfg_.floor_height), len = f.length();
    const int bays = static_cast<int>((len - 1.0f) / st.bay);
    std::vector<Opening> openings;
    const float margin = (len - bays * st.bay) / 2.0f;
    for (int k = 0; k < bays; ++k) {
      const float sc = margin + (k + 0.5f) * st.bay;
      const bool door = entrance && k == bays / 2;
      for (int fl = 0; fl < floors; ++fl) {
        const float zf = z0 + fl * fh;
        if (fl == 0 && door) {
          openings.push_back({sc - 0.75f, sc + 0.75f, zf, zf + 2.4f, 0.7f});
          continue;
        }
        if (fl == 0 && st.shop && street_side) {
          const float w = st.bay * 0.4f;
          openings.push_back({sc - w, sc + w, zf + 0.45f, zf + 2.6f, 0.25f});
          continue;
        }
        const bool balcony = fl > 0 && street_side && st.balconies > 0.0f && rng_.chance(st.balconies);
        if (balcony) {
          openings.push_back({sc - st.window_w / 2, sc + st.window_w / 2, zf, zf + 2.3f, st.depth});
          const float b0 = sc - st.bay / 2 + 0.15f, b1 = sc + st.bay / 2 - 0.15f, out = -1.2f;
          f.box(mb_, b0, b1, zf - 0.18f, zf, out, 0.0f, kAllFaces & ~kFaceMaxY);
          f.box(mb_, b0, b1, zf, zf + 1.0f, out, out + 0.06f, kAllFaces & ~kFaceMinZ);
          f.box(mb_, b0, b0 + 0.05f, zf, zf + 1.0f, out + 0.06f, 0.0f, kAllFaces & ~(kFaceMinZ | kFaceMaxY));
          f.box(mb_, b1 - 0.05f, b1, zf, zf + 1.0f, out + 0.06f, 0.0f, kAllFaces & ~(kFaceMinZ | kFaceMaxY));
          continue;
        }
        const float s0 = sc - st.window_w / 2, s1 = sc + st.window_w / 2, w0 = zf + 0.9f;
        const float w1 = w0 + st.window_h, d = st.depth;
        openings.push_back({s0, s1, w0, w1, d});
        if (st.ledges)
          f.box(mb_, s0 - 0.08f, s1 + 0.08f, w0 - 0.07f, w0, -0.1f, 0.0f, kAllFaces & ~kFaceMaxY);
        if (st.mullions) {
          // A cross of glazing bars in front of the glass.
          const float zt = w0 + 0.7f * st.window_h;
          f.box(mb_, sc - 0.03f, sc + 0.03f, w0, w1, d - 0.07f, d,
                kAllFaces & ~(kFaceMaxY | kFaceMinZ | kFaceMaxZ));
          f.box(mb_, s0, sc - 0.03f, zt - 0.03f, zt + 0.03f, d - 0.07f, d,
                kAllFaces & ~(kFaceMaxY | kFaceMinX | kFaceMaxX));
          f.box(mb_, sc + 0.03f, s1, zt - 0.03f, zt + 0.03f, d - 0.07f, d,
                kAllFaces & ~(kFaceMaxY | kFaceMinX | kFaceMaxX));
        }
      }
    }
    f.wall(mb_, z0, z0 + floors * fh, openings);
    if (st.string_course && floors > 1)
      f.box(mb_, 0.0f, len, z0 + fh - 0.12f, z0 + fh + 0.12f, -0.12f, 0.0f, kAllFaces & ~kFaceMaxY);
  }

  void outer_verge() {
    const float sw = static_cast<float>(cfg_.sidewalk_width), z = static_cast<float>(cfg_.kerb_height);
    const float X0 = xe_.front(), X1 = xe_.back(), Y0 = ye_.front(), Y1 = ye_.back();
    const float ix0 = xe_[1], ix1 = xe_[xe_.size() - 2], iy0 = ye_[1], iy1 = ye_[ye_.size() - 2];
    // Kerbs of the verge face inwards: the verge lies to the left walking clockwise around the city.
    sidewalk(Vec2f(ix0, iy0), Vec2f(ix0, iy1), sw);
    sidewalk(Vec2f(ix0, iy1), Vec2f(ix1, iy1), sw);
    sidewalk(Vec2f(ix1, iy1), Vec2f(ix1, iy0), sw);
    sidewalk(Vec2f(ix1, iy0), Vec2f(ix0, iy0), sw);
    const float t = 0.3f, h = 2.5f;
    mb_.box({X0, Y0, z}, {X0 + t, Y1, z + h}, kAllFaces & ~kFaceMinZ);
    mb_.box({X1 - t, Y0, z}, {X1, Y1, z + h}, kAllFaces & ~kFaceMinZ);
    mb_.box({X0 + t, Y0, z}, {X1 - t, Y0 + t, z + h}, kAllFaces & ~(kFaceMinZ | kFaceMinX | kFaceMaxX));
    mb_.box({X0 + t, Y1 - t, z}, {X1 - t, Y1, z + h}, kAllFaces & ~(kFaceMinZ | kFaceMinX | kFaceMaxX));
  }

  // Cars along both kerbs of every street segment, clear of the intersections.
  void parked_cars() {
    const float half = static_cast<float>(cfg_.road_width) / 2.0f;
    for (int b = 1; b < cells_y() - 1; ++b) {
      for (int a = 1; a < cells_x() - 1; ++a) {
        if (!is_road(a, b) || (a % 2 == 1 && b % 2 == 1)) continue;  // intersections stay clear
        const Rect c = cell(a, b);
        const bool along_y = a % 2 == 1;
        const float centre = along_y ? (c.x0 + c.x1) / 2 : (c.y0 + c.y1) / 2;
        const float lo = (along_y ? c.y0 : c.x0) + 3.0f, hi = (along_y ? c.y1 : c.x1) - 3.0f;
        for (float side : {-1.0f, 1.0f}) {
          for (float s = lo; s + 6.0f <= hi; s += 6.0f) {
            if (!rng_.chance(cfg_.parking_fraction)) continue;
            const float width = rng_.uniform(1.7f, 1.95f);
            const float offset = centre + side * (half - 0.25f - width / 2);
            const float pos = s + 3.0f + rng_.uniform(-0.5f, 0.5f);
            const float yaw = (along_y ? std::numbers::pi_v<float> / 2 : 0.0f) +
                              (rng_.chance(0.5) ? std::numbers::pi_v<float> : 0.0f);
            car(along_y ? Vec2f(offset, pos) : Vec2f(pos, offset), yaw, width);
          }
        }
      }
    }
  }

  // Body with a bevelled bonnet, a cabin with slanted screens, four wheels: boxy but not one box.
  void car(const Vec2f& p, float yaw, float width) {
    const bool van = rng_.chance(0.15);
    const float L = van ? rng_.uniform(4.8f, 5.4f) : rng_.uniform(3.8f, 4.8f), W = width;
    const float wheel_r = van ? 0.36f : 0.32f, body_lo = wheel_r * 0.9f, body_hi = van ? 1.2f : 0.95f;
    Eigen::Isometry3f t = Eigen::Isometry3f::Identity();
    t.translate(Vec3f(p.x(), p.y(), 0.0f));
    t.rotate(Eigen::AngleAxisf(yaw, Vec3f::UnitZ()));
    mb_.set_transform(t);
    const float hl = L / 2, hw = W / 2;
    mb_.hexahedron({Vec3f(-hl, -hw, body_lo), Vec3f(hl, -hw, body_lo), Vec3f(-hl, hw, body_lo),
                    Vec3f(hl, hw, body_lo), Vec3f(-hl + 0.1f, -hw, body_hi), Vec3f(hl - 0.25f, -hw, body_hi),
                    Vec3f(-hl + 0.1f, hw, body_hi), Vec3f(hl - 0.25f, hw, body_hi)});
    const float cab_hi = van ? 2.1f : body_hi + rng_.uniform(0.45f, 0.6f);
    const float rear = van ? -hl + 0.15f : -hl + 0.45f, front = van ? hl - 1.1f : hl - 1.4f;
    const float slant_r = van ? 0.05f : 0.3f, slant_f = van ? 0.35f : 0.55f;
    mb_.hexahedron({Vec3f(rear, -hw + 0.06f, body_hi), Vec3f(front, -hw + 0.06f, body_hi),
                    Vec3f(rear, hw - 0.06f, body_hi), Vec3f(front, hw - 0.06f, body_hi),
                    Vec3f(rear + slant_r, -hw + 0.18f, cab_hi), Vec3f(front - slant_f, -hw + 0.18f, cab_hi),
                    Vec3f(rear + slant_r, hw - 0.18f, cab_hi), Vec3f(front - slant_f, hw - 0.18f, cab_hi)},
                   kAllFaces & ~kFaceMinZ);
    const float ax = hl - 0.8f;
    for (float x : {-ax, ax})
      for (float y : {-1.0f, 1.0f})
        mb_.cylinder({x, y * (hw - 0.24f), wheel_r}, {x, y * (hw + 0.01f), wheel_r}, wheel_r, 10);
    mb_.reset_transform();
  }

  const CityConfig& cfg_;
  City& city_;
  SceneRng rng_;
  MeshBuilder mb_;
  std::vector<float> xe_, ye_;
};

void check(bool ok, const std::string& field, const std::string& allowed) {
  if (!ok) throw Error("city config: " + field + " must be " + allowed);
}

}  // namespace

void CityConfig::validate() const {
  check(blocks_x >= 1 && blocks_x <= 50 && blocks_y >= 1 && blocks_y <= 50, "blocks_x/blocks_y",
        "in [1, 50]");
  check(std::isfinite(lot_size) && lot_size >= 10.0 && lot_size <= 500.0, "lot_size", "in [10, 500] m");
  check(std::isfinite(road_width) && road_width >= 6.0 && road_width <= 60.0, "road_width", "in [6, 60] m");
  check(std::isfinite(sidewalk_width) && sidewalk_width >= 1.5 && sidewalk_width <= 20.0, "sidewalk_width",
        "in [1.5, 20] m");
  check(std::isfinite(kerb_height) && kerb_height >= 0.02 && kerb_height <= 0.5, "kerb_height",
        "in [0.02, 0.5] m");
  check(std::isfinite(margin) && margin >= 1.0 && margin <= 200.0, "margin", "in [1, 200] m");
  check(min_floors >= 1 && max_floors >= min_floors && max_floors <= 60, "min_floors/max_floors",
        "1 <= min_floors <= max_floors <= 60");
  check(std::isfinite(floor_height) && floor_height >= 2.7 && floor_height <= 6.0, "floor_height",
        "in [2.7, 6] m");
  check(park_fraction >= 0.0 && park_fraction <= 1.0, "park_fraction", "in [0, 1]");
  check(parking_fraction >= 0.0 && parking_fraction <= 1.0, "parking_fraction", "in [0, 1]");
  check(std::isfinite(furniture_spacing) && furniture_spacing >= 2.0, "furniture_spacing", ">= 2 m");
  check(std::isfinite(max_edge) && max_edge >= 0.1, "max_edge", ">= 0.1 m");
}

City generate_city(const CityConfig& config) {
  config.validate();
  City city;
  CityGenerator(config, city).run();
  return city;
}

}  // namespace dnmap
