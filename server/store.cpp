#include "dnmap/server/store.hpp"

#include <sqlite3.h>
#include <zstd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>

namespace dnmap::server {
namespace {

// 2: submap_regions.absorbed, replays and the pruned count (retention); 3: handoffs (shards); a version 1
// or 2 store is upgraded.
constexpr int kSchemaVersion = 3;
// Above limits.max_points' own range: a stored count beyond it is corrupt, and never allocated for.
constexpr uint64_t kMaxStoredPoints = 100'000'000;
// Above update.replay_samples' own range: a stored replay beyond it is corrupt, and never allocated for.
constexpr uint64_t kMaxStoredSamples = 100'000'000;

// Throws the error of the connection's last call: StoreFull for a full disk (or page limit), else Error.
[[noreturn]] void throw_sqlite(sqlite3* db, const std::string& path, const std::string& what, const char* msg) {
  const std::string text = "store '" + path + "': " + what + (what.empty() ? "" : ": ") + msg;
  if ((sqlite3_extended_errcode(db) & 0xff) == SQLITE_FULL)
    throw StoreFull(text + " (the disk is full: nothing was written; free space and the server resumes)");
  throw Error(text);
}

double now_seconds() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// A prepared statement that finalizes itself; bind and step through it.
class Statement {
 public:
  Statement(sqlite3* db, const char* sql, const std::string& path) : db_(db), path_(path) {
    if (sqlite3_prepare_v2(db, sql, -1, &stmt_, nullptr) != SQLITE_OK) fail("prepare");
  }
  ~Statement() { sqlite3_finalize(stmt_); }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  Statement& bind(int i, int64_t v) {
    check(sqlite3_bind_int64(stmt_, i, v), "bind");
    return *this;
  }
  Statement& bind(int i, double v) {
    check(sqlite3_bind_double(stmt_, i, v), "bind");
    return *this;
  }
  Statement& bind(int i, const std::string& v) {
    check(sqlite3_bind_text(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT), "bind");
    return *this;
  }
  Statement& bind_blob(int i, const void* data, size_t n) {
    check(sqlite3_bind_blob64(stmt_, i, n ? data : "", n, SQLITE_TRANSIENT), "bind");
    return *this;
  }
  // True while a row is available.
  bool step() {
    const int rc = sqlite3_step(stmt_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    fail("step");
    return false;
  }
  int64_t i64(int col) const { return sqlite3_column_int64(stmt_, col); }
  double f64(int col) const { return sqlite3_column_double(stmt_, col); }
  std::string text(int col) const {
    const auto* p = sqlite3_column_text(stmt_, col);
    return p ? std::string(reinterpret_cast<const char*>(p),
                           static_cast<size_t>(sqlite3_column_bytes(stmt_, col)))
             : std::string();
  }
  std::vector<uint8_t> blob(int col) const {
    const auto* p = static_cast<const uint8_t*>(sqlite3_column_blob(stmt_, col));
    const int n = sqlite3_column_bytes(stmt_, col);
    return p ? std::vector<uint8_t>(p, p + n) : std::vector<uint8_t>();
  }

 private:
  void check(int rc, const char* what) {
    if (rc != SQLITE_OK) fail(what);
  }
  [[noreturn]] void fail(const char* what) {
    throw_sqlite(db_, path_, std::string("sqlite ") + what + " failed", sqlite3_errmsg(db_));
  }
  sqlite3* db_;
  sqlite3_stmt* stmt_ = nullptr;
  std::string path_;
};

// Points are stored as zstd-compressed float32 triples; the blob says how many it holds.
std::vector<uint8_t> compress(const void* data, size_t n) {
  std::vector<uint8_t> out(ZSTD_compressBound(n));
  const size_t r = ZSTD_compress(out.data(), out.size(), data, n, 3);
  if (ZSTD_isError(r)) throw Error(std::string("zstd compression failed: ") + ZSTD_getErrorName(r));
  out.resize(r);
  return out;
}

std::vector<uint8_t> decompress(const std::vector<uint8_t>& in, size_t expected, const std::string& what) {
  std::vector<uint8_t> out(expected);
  const size_t r = ZSTD_decompress(out.data(), out.size(), in.data(), in.size());
  if (ZSTD_isError(r) || r != expected) throw Error("store: " + what + " is corrupt");
  return out;
}

}  // namespace

Store::Store(const std::filesystem::path& path, const StoreOptions& options) : path_(path.string()) {
  if (path.has_parent_path()) std::filesystem::create_directories(path.parent_path());
  if (sqlite3_open_v2(path_.c_str(), &db_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX,
                      nullptr) != SQLITE_OK) {
    const std::string msg = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    throw Error("cannot open store '" + path_ + "': " + msg);
  }
  sqlite3_busy_timeout(db_, 5000);
  try {
    // WAL: readers never block the writer, and a commit appends to the log (one fsync with FULL).
    exec("PRAGMA journal_mode=WAL");
    exec("PRAGMA synchronous=FULL");  // a commit is on disk before the server acknowledges
    exec("PRAGMA foreign_keys=ON");
    if (options.integrity_check_s > 0.0) check_integrity(options.integrity_check_s);
    // The schema in one write transaction: two processes opening the same new store (a server and a tool
    // or a test reading it) take turns instead of both adding a column.
    exec("BEGIN IMMEDIATE");
    exec("CREATE TABLE IF NOT EXISTS meta (name TEXT PRIMARY KEY, value INTEGER NOT NULL)");
    {
      Statement s(db_, "SELECT value FROM meta WHERE name='schema'", path_);
      if (s.step() && (s.i64(0) > kSchemaVersion || s.i64(0) < 1))
        throw Error("store '" + path_ + "' has schema version " + std::to_string(s.i64(0)) +
                    ", this server reads " + std::to_string(kSchemaVersion) + " (and upgrades 1 and 2)");
    }
    exec(
        "CREATE TABLE IF NOT EXISTS submaps (robot_id TEXT NOT NULL, seq INTEGER NOT NULL, stamp REAL NOT "
        "NULL,"
        " frame_id TEXT NOT NULL, px REAL, py REAL, pz REAL, qx REAL, qy REAL, qz REAL, qw REAL,"
        " num_points INTEGER NOT NULL, points BLOB NOT NULL, intensity BLOB NOT NULL, received REAL NOT NULL,"
        " PRIMARY KEY (robot_id, seq))");
    exec(
        "CREATE TABLE IF NOT EXISTS regions (rx INTEGER NOT NULL, ry INTEGER NOT NULL,"
        " generation INTEGER NOT NULL DEFAULT 0, trained_generation INTEGER NOT NULL DEFAULT 0,"
        " dirty_since REAL NOT NULL DEFAULT 0, PRIMARY KEY (rx, ry))");
    exec(
        "CREATE TABLE IF NOT EXISTS submap_regions (robot_id TEXT NOT NULL, seq INTEGER NOT NULL,"
        " rx INTEGER NOT NULL, ry INTEGER NOT NULL, PRIMARY KEY (rx, ry, robot_id, seq),"
        " FOREIGN KEY (robot_id, seq) REFERENCES submaps (robot_id, seq))");
    exec("CREATE INDEX IF NOT EXISTS submap_regions_by_submap ON submap_regions (robot_id, seq)");
    // Version 1 had neither column: added in place (nothing absorbed or pruned yet).
    add_column("submap_regions", "absorbed");
    add_column("submaps", "pruned");
    exec(
        "CREATE TABLE IF NOT EXISTS replays (rx INTEGER NOT NULL, ry INTEGER NOT NULL, seen INTEGER NOT NULL,"
        " iterations INTEGER NOT NULL, num_samples INTEGER NOT NULL, samples BLOB NOT NULL, PRIMARY KEY (rx, "
        "ry))");
    // Shards (docs/scaling.md): submaps this shard took while another holder of their regions was down,
    // kept until that shard has answered them.
    exec(
        "CREATE TABLE IF NOT EXISTS handoffs (shard TEXT NOT NULL, robot_id TEXT NOT NULL, seq INTEGER NOT NULL,"
        " PRIMARY KEY (shard, robot_id, seq))");
    exec(
        "CREATE TABLE IF NOT EXISTS models (version INTEGER PRIMARY KEY, payload BLOB NOT NULL,"
        " created REAL NOT NULL)");
    exec(
        "CREATE TABLE IF NOT EXISTS tiles (rx INTEGER NOT NULL, ry INTEGER NOT NULL, version INTEGER NOT "
        "NULL,"
        " model_version INTEGER NOT NULL, payload BLOB NOT NULL, PRIMARY KEY (rx, ry))");
    exec(("INSERT OR REPLACE INTO meta VALUES ('schema', " + std::to_string(kSchemaVersion) + ")").c_str());
    exec("INSERT OR IGNORE INTO meta VALUES ('pruned', 0)");
    dirty_tiles_of_older_models();
    exec("COMMIT");
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    sqlite3_close(db_);
    throw;
  }
}

Store::~Store() {
  sqlite3_close(db_);
}

void Store::exec(const char* sql) const {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql, nullptr, nullptr, &err) != SQLITE_OK) {
    const std::string msg = err ? err : "unknown error";
    sqlite3_free(err);
    throw_sqlite(db_, path_, "", msg.c_str());
  }
}

void Store::add_column(const char* table, const char* column) {
  Statement cols(db_, ("PRAGMA table_info(" + std::string(table) + ")").c_str(), path_);
  while (cols.step())
    if (cols.text(1) == column) return;
  exec(("ALTER TABLE " + std::string(table) + " ADD COLUMN " + column + " INTEGER NOT NULL DEFAULT 0")
           .c_str());
}

void Store::fail(const std::string& what) const {
  throw_sqlite(db_, path_, what, sqlite3_errmsg(db_));
}

// PRAGMA quick_check reads every page (O(size)): a progress handler abandons it after `seconds`, so a
// store of many GB still opens in bounded time (the check then covered only part of it).
void Store::check_integrity(double seconds) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  sqlite3_progress_handler(
      db_, 10000, [](void* d) { return std::chrono::steady_clock::now() > *static_cast<decltype(deadline)*>(d) ? 1 : 0; },
      const_cast<void*>(static_cast<const void*>(&deadline)));
  std::vector<std::string> problems;
  sqlite3_stmt* stmt = nullptr;
  int rc = sqlite3_prepare_v2(db_, "PRAGMA quick_check(5)", -1, &stmt, nullptr);
  if (rc == SQLITE_OK) {
    while ((rc = sqlite3_step(stmt)) == SQLITE_ROW) {
      const auto* t = sqlite3_column_text(stmt, 0);
      const std::string line = t ? reinterpret_cast<const char*>(t) : "";
      if (line != "ok") problems.push_back(line);
    }
  }
  const bool interrupted = rc == SQLITE_INTERRUPT;
  const std::string msg = sqlite3_errmsg(db_);
  const int code = sqlite3_errcode(db_);
  sqlite3_finalize(stmt);
  sqlite3_progress_handler(db_, 0, nullptr, nullptr);
  if (interrupted) return;  // out of time: what was read so far was sound
  if (rc != SQLITE_DONE || !problems.empty()) {
    std::string detail = problems.empty() ? msg + " (sqlite error " + std::to_string(code) + ")" : std::string();
    for (size_t i = 0; i < problems.size(); ++i) detail += (i ? "; " : "") + problems[i];
    throw Error("store '" + path_ + "' is corrupt (SQLite quick_check: " + detail +
                "); the server will not run on it. Recovery: docs/operations.md, \"A corrupt store\"");
  }
}

Store::PutResult Store::put_submap(const Submap& s, const std::vector<RegionKey>& regions,
                                   const std::vector<std::string>& handoff_to) {
  if (s.sequence > kMaxSubmapSequence || s.points.size() > kMaxStoredPoints)
    throw Error("store: submap " + s.robot_id + "/" + std::to_string(s.sequence) + " is out of the store's range");
  std::lock_guard lock(mutex_);
  exec("BEGIN IMMEDIATE");
  try {
    const auto hand_off = [&] {
      for (const auto& shard : handoff_to) {
        Statement h(db_, "INSERT OR IGNORE INTO handoffs (shard, robot_id, seq) VALUES (?1, ?2, ?3)", path_);
        h.bind(1, shard).bind(2, s.robot_id).bind(3, static_cast<int64_t>(s.sequence)).step();
      }
    };
    if (has_submap(s.robot_id, s.sequence)) {
      Statement pruned(db_, "SELECT pruned FROM submaps WHERE robot_id = ?1 AND seq = ?2", path_);
      pruned.bind(1, s.robot_id).bind(2, static_cast<int64_t>(s.sequence));
      if (handoff_to.empty() || !pruned.step() || pruned.i64(0) != 0) {
        exec("ROLLBACK");
      } else {
        hand_off();
        exec("COMMIT");
      }
      return PutResult::kDuplicate;
    }
    hand_off();
    const auto points = compress(s.points.data(), s.points.size() * sizeof(Vec3f));
    const auto intensity = compress(s.intensity.data(), s.intensity.size() * sizeof(float));
    const double now = now_seconds();
    Statement ins(
        db_,
        "INSERT INTO submaps (robot_id, seq, stamp, frame_id, px, py, pz, qx, qy, qz, qw, num_points, points,"
        " intensity, received) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15)",
        path_);
    ins.bind(1, s.robot_id).bind(2, static_cast<int64_t>(s.sequence)).bind(3, s.stamp).bind(4, s.frame_id);
    ins.bind(5, s.position.x()).bind(6, s.position.y()).bind(7, s.position.z());
    ins.bind(8, s.orientation.x())
        .bind(9, s.orientation.y())
        .bind(10, s.orientation.z())
        .bind(11, s.orientation.w());
    ins.bind(12, static_cast<int64_t>(s.points.size()));
    ins.bind_blob(13, points.data(), points.size()).bind_blob(14, intensity.data(), intensity.size());
    ins.bind(15, now);
    ins.step();
    for (const auto& r : regions) {
      Statement reg(db_,
                    "INSERT INTO regions (rx, ry, generation, trained_generation, dirty_since) VALUES (?1, "
                    "?2, 1, 0, ?3)"
                    " ON CONFLICT (rx, ry) DO UPDATE SET generation = generation + 1,"
                    " dirty_since = CASE WHEN generation > trained_generation THEN dirty_since ELSE ?3 END",
                    path_);
      reg.bind(1, int64_t{r.x}).bind(2, int64_t{r.y}).bind(3, now).step();
      Statement link(
          db_, "INSERT OR IGNORE INTO submap_regions (robot_id, seq, rx, ry) VALUES (?1, ?2, ?3, ?4)", path_);
      link.bind(1, s.robot_id)
          .bind(2, static_cast<int64_t>(s.sequence))
          .bind(3, int64_t{r.x})
          .bind(4, int64_t{r.y});
      link.step();
    }
    exec("COMMIT");
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
  return PutResult::kInserted;
}

bool Store::has_submap(const std::string& robot_id, uint64_t sequence) const {
  std::lock_guard lock(mutex_);
  Statement s(db_, "SELECT 1 FROM submaps WHERE robot_id = ?1 AND seq = ?2", path_);
  s.bind(1, robot_id).bind(2, static_cast<int64_t>(sequence));
  return s.step();
}

std::optional<Submap> Store::get_submap(const std::string& robot_id, uint64_t sequence) const {
  std::lock_guard lock(mutex_);
  Statement s(db_,
              "SELECT stamp, frame_id, px, py, pz, qx, qy, qz, qw, num_points, points, intensity"
              " FROM submaps WHERE robot_id = ?1 AND seq = ?2 AND pruned = 0",
              path_);
  s.bind(1, robot_id).bind(2, static_cast<int64_t>(sequence));
  if (!s.step()) return std::nullopt;
  Submap m;
  m.robot_id = robot_id;
  m.sequence = sequence;
  m.stamp = s.f64(0);
  m.frame_id = s.text(1);
  m.position = Vec3d(s.f64(2), s.f64(3), s.f64(4));
  m.orientation = Eigen::Quaterniond(s.f64(8), s.f64(5), s.f64(6), s.f64(7));
  const std::string what = "submap " + robot_id + "/" + std::to_string(sequence);
  const int64_t stored_points = s.i64(9);
  if (stored_points < 0 || static_cast<uint64_t>(stored_points) > kMaxStoredPoints)
    throw Error("store: " + what + " has an implausible point count " + std::to_string(stored_points));
  const auto n = static_cast<size_t>(stored_points);
  const auto pts = decompress(s.blob(10), n * sizeof(Vec3f), what + " points");
  m.points.resize(n);
  std::memcpy(static_cast<void*>(m.points.data()), pts.data(), pts.size());
  const auto blob = s.blob(11);
  const unsigned long long ni = blob.empty() ? 0 : ZSTD_getFrameContentSize(blob.data(), blob.size());
  if (ni != 0) {
    if (ni != n * sizeof(float)) throw Error("store: " + what + " intensity is corrupt");
    const auto in = decompress(blob, ni, what + " intensity");
    m.intensity.resize(n);
    std::memcpy(m.intensity.data(), in.data(), in.size());
  }
  return m;
}

std::vector<SubmapKey> Store::submaps_in_region(const RegionKey& region) const {
  std::lock_guard lock(mutex_);
  Statement s(db_,
              "SELECT robot_id, seq FROM submap_regions WHERE rx = ?1 AND ry = ?2 AND absorbed = 0"
              " ORDER BY robot_id, seq",
              path_);
  s.bind(1, int64_t{region.x}).bind(2, int64_t{region.y});
  std::vector<SubmapKey> keys;
  while (s.step()) keys.push_back({s.text(0), static_cast<uint64_t>(s.i64(1))});
  return keys;
}

std::vector<RegionKey> Store::regions_of(const std::string& robot_id, uint64_t sequence) const {
  std::lock_guard lock(mutex_);
  Statement s(db_, "SELECT rx, ry FROM submap_regions WHERE robot_id = ?1 AND seq = ?2 ORDER BY rx, ry",
              path_);
  s.bind(1, robot_id).bind(2, static_cast<int64_t>(sequence));
  std::vector<RegionKey> out;
  while (s.step()) out.push_back({static_cast<int32_t>(s.i64(0)), static_cast<int32_t>(s.i64(1))});
  return out;
}

std::vector<std::pair<int64_t, SubmapKey>> Store::submaps_after(int64_t after, size_t limit) const {
  std::lock_guard lock(mutex_);
  Statement s(db_, "SELECT rowid, robot_id, seq FROM submaps WHERE rowid > ?1 ORDER BY rowid LIMIT ?2", path_);
  s.bind(1, after).bind(2, static_cast<int64_t>(limit));
  std::vector<std::pair<int64_t, SubmapKey>> out;
  while (s.step()) out.push_back({s.i64(0), SubmapKey{s.text(1), static_cast<uint64_t>(s.i64(2))}});
  return out;
}

uint64_t Store::submap_count() const {
  std::lock_guard lock(mutex_);
  Statement s(db_, "SELECT COUNT(*) FROM submaps", path_);
  s.step();
  return static_cast<uint64_t>(s.i64(0));
}

std::vector<RobotCounts> Store::robot_counts(size_t limit) const {
  std::lock_guard lock(mutex_);
  // With one max() aggregate SQLite takes the bare columns (the pose) from the row holding the maximum.
  Statement s(db_,
              "SELECT robot_id, MAX(seq), COUNT(*), SUM(num_points), px, py, pz, qx, qy, qz, qw FROM submaps"
              " GROUP BY robot_id ORDER BY (SELECT MAX(rowid) FROM submaps s2 WHERE s2.robot_id = submaps.robot_id)"
              " DESC, robot_id LIMIT ?1",
              path_);
  s.bind(1, static_cast<int64_t>(std::min<size_t>(limit, INT64_MAX)));
  std::vector<RobotCounts> out;
  while (s.step()) {
    RobotCounts c;
    c.robot_id = s.text(0);
    c.max_sequence = static_cast<uint64_t>(s.i64(1));
    c.accepted = static_cast<uint64_t>(s.i64(2));
    c.points = static_cast<uint64_t>(s.i64(3));
    c.last_position = Vec3d(s.f64(4), s.f64(5), s.f64(6));
    c.last_orientation = Eigen::Quaterniond(s.f64(10), s.f64(7), s.f64(8), s.f64(9));
    out.push_back(std::move(c));
  }
  return out;
}

void Store::put_model(uint64_t version, const std::vector<uint8_t>& payload) {
  std::lock_guard lock(mutex_);
  Statement s(db_, "INSERT OR REPLACE INTO models VALUES (?1, ?2, ?3)", path_);
  s.bind(1, static_cast<int64_t>(version))
      .bind_blob(2, payload.data(), payload.size())
      .bind(3, now_seconds());
  s.step();
}

void Store::install_model(uint64_t version, const std::vector<uint8_t>& payload) {
  std::lock_guard lock(mutex_);
  exec("BEGIN IMMEDIATE");
  try {
    put_model(version, payload);
    mark_all_dirty();
    exec("COMMIT");
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
}

size_t Store::dirty_tiles_of_older_models() {
  std::lock_guard lock(mutex_);
  Statement r(db_,
              "UPDATE regions SET trained_generation = 0, dirty_since = ?1 WHERE generation > 0 AND"
              " generation <= trained_generation AND EXISTS (SELECT 1 FROM tiles t WHERE t.rx = regions.rx AND"
              " t.ry = regions.ry AND t.model_version < (SELECT MAX(version) FROM models))",
              path_);
  r.bind(1, now_seconds()).step();
  return static_cast<size_t>(sqlite3_changes(db_));
}

std::optional<std::pair<uint64_t, std::vector<uint8_t>>> Store::latest_model() const {
  std::lock_guard lock(mutex_);
  Statement s(db_, "SELECT version, payload FROM models ORDER BY version DESC LIMIT 1", path_);
  if (!s.step()) return std::nullopt;
  return std::make_pair(static_cast<uint64_t>(s.i64(0)), s.blob(1));
}

void Store::put_tile(const TileRecord& t, uint64_t trained_generation) {
  std::lock_guard lock(mutex_);
  exec("BEGIN IMMEDIATE");
  try {
    Statement s(db_, "INSERT OR REPLACE INTO tiles VALUES (?1, ?2, ?3, ?4, ?5)", path_);
    s.bind(1, int64_t{t.region.x}).bind(2, int64_t{t.region.y}).bind(3, static_cast<int64_t>(t.tile_version));
    s.bind(4, static_cast<int64_t>(t.model_version)).bind_blob(5, t.payload.data(), t.payload.size());
    s.step();
    Statement r(db_,
                "INSERT INTO regions (rx, ry, generation, trained_generation) VALUES (?1, ?2, ?3, ?3)"
                " ON CONFLICT (rx, ry) DO UPDATE SET trained_generation = MAX(trained_generation, ?3),"
                " dirty_since = CASE WHEN generation > MAX(trained_generation, ?3) THEN ?4 ELSE 0 END",
                path_);
    r.bind(1, int64_t{t.region.x})
        .bind(2, int64_t{t.region.y})
        .bind(3, static_cast<int64_t>(trained_generation));
    r.bind(4, now_seconds()).step();
    exec("COMMIT");
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
}

void Store::replace_tile(const TileRecord& t) {
  std::lock_guard lock(mutex_);
  Statement s(db_, "INSERT OR REPLACE INTO tiles VALUES (?1, ?2, ?3, ?4, ?5)", path_);
  s.bind(1, int64_t{t.region.x}).bind(2, int64_t{t.region.y}).bind(3, static_cast<int64_t>(t.tile_version));
  s.bind(4, static_cast<int64_t>(t.model_version)).bind_blob(5, t.payload.data(), t.payload.size());
  s.step();
}

void Store::mark_trained(const RegionKey& region, uint64_t trained_generation) {
  std::lock_guard lock(mutex_);
  Statement r(db_,
              "UPDATE regions SET trained_generation = MAX(trained_generation, ?3),"
              " dirty_since = CASE WHEN generation > MAX(trained_generation, ?3) THEN ?4 ELSE 0 END"
              " WHERE rx = ?1 AND ry = ?2",
              path_);
  r.bind(1, int64_t{region.x}).bind(2, int64_t{region.y}).bind(3, static_cast<int64_t>(trained_generation));
  r.bind(4, now_seconds()).step();
}

void Store::mark_all_dirty() {
  std::lock_guard lock(mutex_);
  Statement r(db_, "UPDATE regions SET trained_generation = 0, dirty_since = ?1 WHERE generation > 0", path_);
  r.bind(1, now_seconds()).step();
}

std::optional<TileRecord> Store::tile(const RegionKey& region) const {
  std::lock_guard lock(mutex_);
  Statement s(db_, "SELECT version, model_version, payload FROM tiles WHERE rx = ?1 AND ry = ?2", path_);
  s.bind(1, int64_t{region.x}).bind(2, int64_t{region.y});
  if (!s.step()) return std::nullopt;
  return TileRecord{region, static_cast<uint64_t>(s.i64(0)), static_cast<uint64_t>(s.i64(1)), s.blob(2)};
}

std::vector<TileRecord> Store::tiles() const {
  std::lock_guard lock(mutex_);
  Statement s(db_, "SELECT rx, ry, version, model_version, payload FROM tiles ORDER BY rx, ry", path_);
  std::vector<TileRecord> out;
  while (s.step())
    out.push_back({{static_cast<int32_t>(s.i64(0)), static_cast<int32_t>(s.i64(1))},
                   static_cast<uint64_t>(s.i64(2)),
                   static_cast<uint64_t>(s.i64(3)),
                   s.blob(4)});
  return out;
}

std::vector<RegionState> Store::regions() const {
  std::lock_guard lock(mutex_);
  Statement s(db_,
              "SELECT r.rx, r.ry, r.generation, r.trained_generation, r.dirty_since, COALESCE(t.version, 0)"
              " FROM regions r LEFT JOIN tiles t ON t.rx = r.rx AND t.ry = r.ry"
              " ORDER BY (r.generation > r.trained_generation) DESC, r.dirty_since, r.rx, r.ry",
              path_);
  std::vector<RegionState> out;
  while (s.step())
    out.push_back({{static_cast<int32_t>(s.i64(0)), static_cast<int32_t>(s.i64(1))},
                   static_cast<uint64_t>(s.i64(2)),
                   static_cast<uint64_t>(s.i64(3)),
                   static_cast<uint64_t>(s.i64(5)),
                   s.f64(4)});
  return out;
}

std::vector<RegionState> Store::dirty_regions() const {
  std::lock_guard lock(mutex_);
  std::vector<RegionState> out;
  for (auto& r : regions())
    if (r.dirty()) out.push_back(r);
  return out;
}

size_t Store::put_replay(const RegionKey& region, const ReplayRecord& replay,
                         const std::vector<SubmapKey>& absorbed) {
  if (replay.samples.size() > kMaxStoredSamples)
    throw Error("store: a replay of " + std::to_string(replay.samples.size()) +
                " samples is out of the store's range");
  const auto blob = compress(replay.samples.data(), replay.samples.size() * sizeof(RaySample));
  std::lock_guard lock(mutex_);
  exec("BEGIN IMMEDIATE");
  size_t pruned = 0;
  try {
    Statement put(db_, "INSERT OR REPLACE INTO replays VALUES (?1, ?2, ?3, ?4, ?5, ?6)", path_);
    put.bind(1, int64_t{region.x}).bind(2, int64_t{region.y}).bind(3, static_cast<int64_t>(replay.seen));
    put.bind(4, static_cast<int64_t>(replay.iterations)).bind(5, static_cast<int64_t>(replay.samples.size()));
    put.bind_blob(6, blob.data(), blob.size()).step();
    for (const auto& key : absorbed) {
      Statement mark(
          db_,
          "UPDATE submap_regions SET absorbed = 1 WHERE robot_id = ?1 AND seq = ?2 AND rx = ?3 AND ry = ?4",
          path_);
      mark.bind(1, key.robot_id).bind(2, static_cast<int64_t>(key.sequence));
      mark.bind(3, int64_t{region.x}).bind(4, int64_t{region.y}).step();
      Statement open(db_, "SELECT 1 FROM submap_regions WHERE robot_id = ?1 AND seq = ?2 AND absorbed = 0",
                     path_);
      open.bind(1, key.robot_id).bind(2, static_cast<int64_t>(key.sequence));
      if (open.step()) continue;  // another region still trains on it
      Statement handing(db_, "SELECT 1 FROM handoffs WHERE robot_id = ?1 AND seq = ?2", path_);
      handing.bind(1, key.robot_id).bind(2, static_cast<int64_t>(key.sequence));
      if (handing.step()) continue;  // still to be handed to a shard that was down: its points stay
      Statement links(db_, "DELETE FROM submap_regions WHERE robot_id = ?1 AND seq = ?2", path_);
      links.bind(1, key.robot_id).bind(2, static_cast<int64_t>(key.sequence)).step();
      // The row stays (a re-sent copy is still a duplicate, the robot's counts and last pose stay); its
      // points and intensities go.
      Statement del(
          db_,
          "UPDATE submaps SET points = x'', intensity = x'', pruned = 1 WHERE robot_id = ?1 AND seq = ?2"
          " AND pruned = 0",
          path_);
      del.bind(1, key.robot_id).bind(2, static_cast<int64_t>(key.sequence)).step();
      pruned += static_cast<size_t>(sqlite3_changes(db_));
    }
    Statement count(db_, "UPDATE meta SET value = value + ?1 WHERE name = 'pruned'", path_);
    count.bind(1, static_cast<int64_t>(pruned)).step();
    exec("COMMIT");
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
  return pruned;
}

std::optional<ReplayRecord> Store::replay(const RegionKey& region) const {
  std::lock_guard lock(mutex_);
  Statement s(db_, "SELECT seen, iterations, num_samples, samples FROM replays WHERE rx = ?1 AND ry = ?2",
              path_);
  s.bind(1, int64_t{region.x}).bind(2, int64_t{region.y});
  if (!s.step()) return std::nullopt;
  const std::string what =
      "replay of region (" + std::to_string(region.x) + "," + std::to_string(region.y) + ")";
  const int64_t n = s.i64(2);
  if (n < 0 || static_cast<uint64_t>(n) > kMaxStoredSamples || s.i64(0) < n || s.i64(1) < 0)
    throw Error("store: " + what + " is corrupt (" + std::to_string(n) + " samples)");
  ReplayRecord r;
  r.seen = static_cast<uint64_t>(s.i64(0));
  r.iterations = static_cast<uint64_t>(s.i64(1));
  const auto bytes = decompress(s.blob(3), static_cast<size_t>(n) * sizeof(RaySample), what);
  r.samples.resize(static_cast<size_t>(n));
  std::memcpy(static_cast<void*>(r.samples.data()), bytes.data(), bytes.size());
  for (const auto& x : r.samples)
    if (!std::isfinite(x.x) || !std::isfinite(x.y) || !std::isfinite(x.z) || !std::isfinite(x.sdf))
      throw Error("store: " + what + " holds a sample that is not finite");
  return r;
}

std::vector<std::pair<RegionKey, uint64_t>> Store::replay_iterations() const {
  std::lock_guard lock(mutex_);
  Statement s(db_, "SELECT rx, ry, iterations FROM replays ORDER BY rx, ry", path_);
  std::vector<std::pair<RegionKey, uint64_t>> out;
  while (s.step())
    out.push_back(
        {{static_cast<int32_t>(s.i64(0)), static_cast<int32_t>(s.i64(1))}, static_cast<uint64_t>(s.i64(2))});
  return out;
}

uint64_t Store::used_bytes() const {
  std::lock_guard lock(mutex_);
  auto pragma = [&](const char* sql) {
    Statement s(db_, sql, path_);
    s.step();
    return static_cast<uint64_t>(s.i64(0));
  };
  const uint64_t pages = pragma("PRAGMA page_count"), free_pages = pragma("PRAGMA freelist_count");
  return (pages - std::min(pages, free_pages)) * pragma("PRAGMA page_size");
}

std::vector<SubmapKey> Store::handoffs(const std::string& shard, size_t limit) const {
  std::lock_guard lock(mutex_);
  Statement s(db_, "SELECT robot_id, seq FROM handoffs WHERE shard = ?1 ORDER BY robot_id, seq LIMIT ?2", path_);
  s.bind(1, shard).bind(2, static_cast<int64_t>(std::min<size_t>(limit, INT64_MAX)));
  std::vector<SubmapKey> out;
  while (s.step()) out.push_back({s.text(0), static_cast<uint64_t>(s.i64(1))});
  return out;
}

void Store::remove_handoff(const std::string& shard, const SubmapKey& key) {
  std::lock_guard lock(mutex_);
  Statement s(db_, "DELETE FROM handoffs WHERE shard = ?1 AND robot_id = ?2 AND seq = ?3", path_);
  s.bind(1, shard).bind(2, key.robot_id).bind(3, static_cast<int64_t>(key.sequence)).step();
}

std::map<std::string, uint64_t> Store::handoff_counts() const {
  std::lock_guard lock(mutex_);
  Statement s(db_, "SELECT shard, COUNT(*) FROM handoffs GROUP BY shard", path_);
  std::map<std::string, uint64_t> out;
  while (s.step()) out[s.text(0)] = static_cast<uint64_t>(s.i64(1));
  return out;
}

uint64_t Store::pruned_count() const {
  std::lock_guard lock(mutex_);
  Statement s(db_, "SELECT value FROM meta WHERE name = 'pruned'", path_);
  return s.step() ? static_cast<uint64_t>(s.i64(0)) : 0;
}

const RegionState* most_urgent(std::span<const RegionState> dirty, double window,
                               const std::function<bool(const RegionState&)>& ready) {
  const RegionState* pick = nullptr;
  double oldest = 0.0;
  for (const auto& r : dirty) {
    if (pick && r.dirty_since > oldest + window) break;
    if (!ready(r)) continue;
    if (!pick) oldest = r.dirty_since;
    if (!pick || r.generation - r.trained_generation > pick->generation - pick->trained_generation) pick = &r;
  }
  return pick;
}

}  // namespace dnmap::server
