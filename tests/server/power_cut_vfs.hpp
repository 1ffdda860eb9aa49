#pragma once
// A power cut for SQLite: a VFS over the default one that passes every call through and also keeps, for
// each file, its durable image (the content as of the file's last xSync) and the writes since. At the cut
// (the N-th write, truncate or sync from now) every later call fails, as if the machine lost power; then
// `materialize` writes what a disk could hold after the cut into another folder: the durable images, and
// in the torn mode also a random subset of the unsynced writes (each whole, cut short, or lost).
// The shared-memory index (-shm) is not a file SQLite needs after a crash: it is rebuilt from the log.
#include <sqlite3.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

namespace dnmap::test {

class PowerCutVfs {
 public:
  // Registers itself as SQLite's default VFS until destroyed.
  PowerCutVfs() : base_(sqlite3_vfs_find(nullptr)) {
    if (!base_) throw std::runtime_error("no default SQLite VFS");
    vfs_.iVersion = 2;
    vfs_.szOsFile = static_cast<int>(sizeof(File)) + base_->szOsFile;
    vfs_.mxPathname = base_->mxPathname;
    vfs_.zName = "dnmap_power_cut";
    vfs_.pAppData = this;
    vfs_.xOpen = &PowerCutVfs::open;
    vfs_.xDelete = &PowerCutVfs::remove;
    vfs_.xAccess = [](sqlite3_vfs* v, const char* n, int f, int* out) { return base(v)->xAccess(base(v), n, f, out); };
    vfs_.xFullPathname = [](sqlite3_vfs* v, const char* n, int size, char* out) {
      return base(v)->xFullPathname(base(v), n, size, out);
    };
    vfs_.xRandomness = [](sqlite3_vfs* v, int n, char* out) { return base(v)->xRandomness(base(v), n, out); };
    vfs_.xSleep = [](sqlite3_vfs* v, int us) { return base(v)->xSleep(base(v), us); };
    vfs_.xCurrentTime = [](sqlite3_vfs* v, double* t) { return base(v)->xCurrentTime(base(v), t); };
    vfs_.xGetLastError = [](sqlite3_vfs* v, int n, char* out) { return base(v)->xGetLastError(base(v), n, out); };
    vfs_.xCurrentTimeInt64 = [](sqlite3_vfs* v, sqlite3_int64* t) {
      return base(v)->xCurrentTimeInt64(base(v), t);
    };
    if (sqlite3_vfs_register(&vfs_, 1) != SQLITE_OK) throw std::runtime_error("cannot register the VFS");
  }
  ~PowerCutVfs() {
    sqlite3_vfs_register(base_, 1);
    sqlite3_vfs_unregister(&vfs_);
  }
  PowerCutVfs(const PowerCutVfs&) = delete;
  PowerCutVfs& operator=(const PowerCutVfs&) = delete;

  // The power goes after `n` more writes, truncates and syncs (the n-th fails); 0: never.
  void cut_after(uint64_t n) { cut_at_ = n ? ops_ + n : 0; }
  bool cut() const { return cut_; }
  uint64_t operations() const { return ops_; }
  uint64_t syncs() const { return syncs_; }

  enum class Loss { kEverythingUnsynced, kTorn };
  // Writes every file the disk could hold after the cut into `dir` (same file names).
  void materialize(const std::filesystem::path& dir, Loss loss, std::mt19937& rng) const {
    std::filesystem::create_directories(dir);
    for (const auto& [path, image] : files_) {
      std::vector<uint8_t> bytes = image.durable;
      bool exists = image.durable_exists;
      if (loss == Loss::kTorn) {
        for (const auto& op : image.pending) {
          const int fate = static_cast<int>(rng() % 3);  // 0 lost, 1 whole, 2 cut short
          if (fate == 0) continue;
          exists = true;
          if (op.truncate) {
            bytes.resize(static_cast<size_t>(op.offset));
            continue;
          }
          size_t n = op.data.size();
          if (fate == 2) n = rng() % (n + 1);
          apply(bytes, op.offset, op.data.data(), n);
        }
      }
      if (!exists) continue;
      std::ofstream f(dir / std::filesystem::path(path).filename(), std::ios::binary | std::ios::trunc);
      f.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
      if (!f) throw std::runtime_error("cannot write the image of " + path);
    }
  }

 private:
  struct Op {
    bool truncate = false;
    int64_t offset = 0;  // a truncate's new size
    std::vector<uint8_t> data;
  };
  struct Image {
    bool durable_exists = false;
    std::vector<uint8_t> durable;
    std::vector<Op> pending;
  };
  struct File {
    sqlite3_file base;  // first: SQLite sees a File as a sqlite3_file
    PowerCutVfs* vfs;
    Image* image;  // null for files without a name (temporary files)
    sqlite3_file* real;
  };

  static sqlite3_vfs* base(sqlite3_vfs* v) { return static_cast<PowerCutVfs*>(v->pAppData)->base_; }
  static File* self(sqlite3_file* f) { return reinterpret_cast<File*>(f); }
  static sqlite3_file* real(sqlite3_file* f) { return self(f)->real; }

  static void apply(std::vector<uint8_t>& bytes, int64_t offset, const uint8_t* data, size_t n) {
    const auto off = static_cast<size_t>(offset);
    if (bytes.size() < off + n) bytes.resize(off + n);
    std::memcpy(bytes.data() + off, data, n);
  }

  // Counts a write, truncate or sync; false once the power is gone.
  bool powered() {
    if (cut_) return false;
    ++ops_;
    if (cut_at_ && ops_ >= cut_at_) cut_ = true;
    return !cut_;
  }

  static int open(sqlite3_vfs* v, const char* name, sqlite3_file* file, int flags, int* out_flags) {
    auto* vfs = static_cast<PowerCutVfs*>(v->pAppData);
    File* f = self(file);
    f->base.pMethods = nullptr;
    f->vfs = vfs;
    f->real = reinterpret_cast<sqlite3_file*>(f + 1);
    f->image = nullptr;
    const int rc = vfs->base_->xOpen(vfs->base_, name, f->real, flags, out_flags);
    if (rc != SQLITE_OK) return rc;
    if (name) {
      auto [it, fresh] = vfs->files_.try_emplace(name);
      if (fresh) {  // a file that was there before the test began is durable as it is
        std::ifstream in(name, std::ios::binary);
        it->second.durable.assign(std::istreambuf_iterator<char>(in), {});
        it->second.durable_exists = !it->second.durable.empty();
      }
      f->image = &it->second;
    }
    f->base.pMethods = &kMethods;
    return SQLITE_OK;
  }

  static int remove(sqlite3_vfs* v, const char* name, int sync_dir) {
    auto* vfs = static_cast<PowerCutVfs*>(v->pAppData);
    if (!vfs->powered()) return SQLITE_IOERR_DELETE;
    const int rc = vfs->base_->xDelete(vfs->base_, name, sync_dir);
    if (rc == SQLITE_OK) vfs->files_.erase(name);
    return rc;
  }

  static int close(sqlite3_file* f) {
    const int rc = real(f)->pMethods ? real(f)->pMethods->xClose(real(f)) : SQLITE_OK;
    f->pMethods = nullptr;
    return rc;
  }
  static int read(sqlite3_file* f, void* out, int n, sqlite3_int64 offset) {
    return real(f)->pMethods->xRead(real(f), out, n, offset);
  }
  static int write(sqlite3_file* f, const void* data, int n, sqlite3_int64 offset) {
    if (!self(f)->vfs->powered()) return SQLITE_IOERR_WRITE;
    const int rc = real(f)->pMethods->xWrite(real(f), data, n, offset);
    if (rc == SQLITE_OK && self(f)->image) {
      const auto* p = static_cast<const uint8_t*>(data);
      self(f)->image->pending.push_back({false, offset, std::vector<uint8_t>(p, p + n)});
    }
    return rc;
  }
  static int truncate(sqlite3_file* f, sqlite3_int64 size) {
    if (!self(f)->vfs->powered()) return SQLITE_IOERR_TRUNCATE;
    const int rc = real(f)->pMethods->xTruncate(real(f), size);
    if (rc == SQLITE_OK && self(f)->image) self(f)->image->pending.push_back({true, size, {}});
    return rc;
  }
  // The real fsync is skipped (the model holds the durable state; the test stays fast).
  static int sync(sqlite3_file* f, int) {
    PowerCutVfs* vfs = self(f)->vfs;
    if (!vfs->powered()) return SQLITE_IOERR_FSYNC;
    ++vfs->syncs_;
    if (Image* image = self(f)->image) {
      for (const auto& op : image->pending) {
        if (op.truncate)
          image->durable.resize(static_cast<size_t>(op.offset));
        else
          apply(image->durable, op.offset, op.data.data(), op.data.size());
      }
      image->pending.clear();
      image->durable_exists = true;
    }
    return SQLITE_OK;
  }
  static int file_size(sqlite3_file* f, sqlite3_int64* size) { return real(f)->pMethods->xFileSize(real(f), size); }
  static int lock(sqlite3_file* f, int l) { return real(f)->pMethods->xLock(real(f), l); }
  static int unlock(sqlite3_file* f, int l) { return real(f)->pMethods->xUnlock(real(f), l); }
  static int check_reserved(sqlite3_file* f, int* out) { return real(f)->pMethods->xCheckReservedLock(real(f), out); }
  static int file_control(sqlite3_file* f, int op, void* arg) {
    return real(f)->pMethods->xFileControl(real(f), op, arg);
  }
  static int sector_size(sqlite3_file* f) { return real(f)->pMethods->xSectorSize(real(f)); }
  static int device(sqlite3_file* f) { return real(f)->pMethods->xDeviceCharacteristics(real(f)); }
  static int shm_map(sqlite3_file* f, int page, int size, int extend, void volatile** out) {
    return real(f)->pMethods->xShmMap(real(f), page, size, extend, out);
  }
  static int shm_lock(sqlite3_file* f, int offset, int n, int flags) {
    return real(f)->pMethods->xShmLock(real(f), offset, n, flags);
  }
  static void shm_barrier(sqlite3_file* f) { real(f)->pMethods->xShmBarrier(real(f)); }
  static int shm_unmap(sqlite3_file* f, int del) { return real(f)->pMethods->xShmUnmap(real(f), del); }

  // Version 2: no memory-mapped access, so every write SQLite makes passes through write().
  static constexpr sqlite3_io_methods kMethods = {
      2,         &close,     &read,    &write,   &truncate,  &sync,      &file_size,   &lock,      &unlock,
      &check_reserved, &file_control, &sector_size, &device, &shm_map, &shm_lock, &shm_barrier, &shm_unmap,
      nullptr,   nullptr};

  sqlite3_vfs* base_;
  sqlite3_vfs vfs_{};
  std::map<std::string, Image> files_;
  uint64_t ops_ = 0, cut_at_ = 0, syncs_ = 0;
  bool cut_ = false;
};

}  // namespace dnmap::test
