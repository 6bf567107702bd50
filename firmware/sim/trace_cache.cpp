#include "sim/trace_cache.hpp"

#include <elf.h>
#include <link.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <system_error>

#include <nlohmann/json.hpp>

namespace pmd::sim {
namespace fs = std::filesystem;
namespace {

constexpr char kMagic[8] = {'P', 'M', 'D', 'T', 'R', 'C', '0', '1'};

// The GNU build id of the main program (the first object dl_iterate_phdr
// reports), as hex; empty without one.
std::string program_build_id() {
  std::string id;
  dl_iterate_phdr(
      [](dl_phdr_info* info, std::size_t, void* out) -> int {
        for (int i = 0; i < info->dlpi_phnum; ++i) {
          const ElfW(Phdr)& ph = info->dlpi_phdr[i];
          if (ph.p_type != PT_NOTE) continue;
          const auto* p = reinterpret_cast<const unsigned char*>(info->dlpi_addr + ph.p_vaddr);
          const unsigned char* end = p + ph.p_memsz;
          while (p + sizeof(ElfW(Nhdr)) <= end) {
            ElfW(Nhdr) n;
            std::memcpy(&n, p, sizeof n);
            const unsigned char* name = p + sizeof n;
            const unsigned char* desc = name + ((n.n_namesz + 3u) & ~3u);
            if (n.n_type == NT_GNU_BUILD_ID && n.n_namesz == 4 && std::memcmp(name, "GNU", 4) == 0 && desc + n.n_descsz <= end) {
              auto* s = static_cast<std::string*>(out);
              char hex[3];
              for (unsigned k = 0; k < n.n_descsz; ++k) {
                std::snprintf(hex, sizeof hex, "%02x", desc[k]);
                *s += hex;
              }
              return 1;
            }
            p = desc + ((n.n_descsz + 3u) & ~3u);
          }
        }
        return 1;  // the main program only
      },
      &id);
  return id;
}

std::uint64_t fnv1a(const std::string& s) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) h = (h ^ c) * 1099511628211ull;
  return h;
}

fs::path entry_path(const TraceCache& cache, const std::string& key) {
  char name[32];
  std::snprintf(name, sizeof name, "%016llx.trace", static_cast<unsigned long long>(fnv1a(key)));
  return cache.dir / name;
}

template <typename T>
void put(std::ofstream& f, const std::vector<T>& v) {
  const std::uint64_t n = v.size();
  f.write(reinterpret_cast<const char*>(&n), sizeof n);
  f.write(reinterpret_cast<const char*>(v.data()), static_cast<std::streamsize>(n * sizeof(T)));
}

template <typename T>
bool get(std::ifstream& f, std::vector<T>& v, std::uint64_t bytes_left) {
  std::uint64_t n = 0;
  if (!f.read(reinterpret_cast<char*>(&n), sizeof n)) return false;
  if (n > bytes_left / sizeof(T)) return false;
  v.resize(n);
  return static_cast<bool>(f.read(reinterpret_cast<char*>(v.data()), static_cast<std::streamsize>(n * sizeof(T))));
}

// Every table in file order; Tables is TraceTables or const TraceTables.
template <typename Tables, typename F>
void each_table(Tables& t, F&& f) {
  f(t.idx);
  for (auto* v : {&t.iu, &t.iv, &t.iu2, &t.iv2}) f(*v);
  for (auto* v : {&t.fu, &t.fv, &t.fu2, &t.fv2, &t.w1, &t.w2, &t.base}) f(*v);
}

// Least recently used first out (a hit touches its entry), until the
// cache is within its size; `keep` (the entry just stored) stays whatever
// its time stamp, which the file system may round below a touched one's.
// Entries other processes remove meanwhile are simply gone.
void trim(const TraceCache& cache, const fs::path& keep) {
  if (cache.max_bytes == 0) return;
  struct Item {
    fs::file_time_type when;
    std::uint64_t size;
    fs::path path;
  };
  std::vector<Item> items;
  std::error_code ec;
  std::uint64_t total = fs::file_size(keep, ec);
  if (ec) total = 0;
  for (const auto& e : fs::directory_iterator(cache.dir, ec)) {
    if (e.path().extension() != ".trace" || e.path() == keep) continue;
    std::error_code e1, e2;
    const auto size = e.file_size(e1);
    const auto when = e.last_write_time(e2);
    if (e1 || e2) continue;
    items.push_back({when, size, e.path()});
    total += size;
  }
  std::sort(items.begin(), items.end(), [](const Item& a, const Item& b) { return a.when < b.when; });
  for (const Item& i : items) {
    if (total <= cache.max_bytes) break;
    fs::remove(i.path, ec);
    total -= i.size;
  }
}

}  // namespace

std::optional<TraceCache> trace_cache_from_env() {
  const char* dir = std::getenv("PMD_SIM_TRACE_CACHE");
  if (dir == nullptr || *dir == '\0') return std::nullopt;
  TraceCache c;
  c.dir = dir;
  c.max_bytes = 4096ull << 20;
  if (const char* mb = std::getenv("PMD_SIM_TRACE_CACHE_MB"); mb != nullptr && *mb != '\0')
    c.max_bytes = std::strtoull(mb, nullptr, 10) << 20;
  return c;
}

std::string trace_key(const Scene& scene) {
  static const std::string build_id = program_build_id();
  if (build_id.empty()) return {};
  nlohmann::json j = scene_to_json(scene);
  j["render"].erase("seed");  // the noise's, applied per frame after the trace
  return build_id + "\n" + j.dump();
}

std::optional<TraceTables> load_trace(const TraceCache& cache, const std::string& key, std::size_t pixels) {
  if (key.empty()) return std::nullopt;
  const fs::path path = entry_path(cache, key);
  std::ifstream f(path, std::ios::binary);
  if (!f) return std::nullopt;
  std::error_code ec;
  const std::uint64_t size = fs::file_size(path, ec);
  if (ec) return std::nullopt;
  char magic[sizeof kMagic];
  std::uint64_t key_size = 0;
  if (!f.read(magic, sizeof magic) || std::memcmp(magic, kMagic, sizeof kMagic) != 0) return std::nullopt;
  if (!f.read(reinterpret_cast<char*>(&key_size), sizeof key_size) || key_size != key.size()) return std::nullopt;
  std::string stored(key_size, '\0');
  if (!f.read(stored.data(), static_cast<std::streamsize>(key_size)) || stored != key) return std::nullopt;
  TraceTables t;
  char rear = 0;
  if (!f.read(&rear, 1)) return std::nullopt;
  t.has_rear = rear != 0;
  bool ok = true;
  each_table(t, [&](auto& v) { ok = ok && get(f, v, size); });
  if (!ok || f.peek() != std::char_traits<char>::eof()) return std::nullopt;
  const std::size_t n = t.idx.size();
  const std::size_t rear_n = t.has_rear ? n : 0;
  for (const auto* v : {&t.iu, &t.iv}) ok = ok && v->size() == n;
  for (const auto* v : {&t.fu, &t.fv, &t.w1}) ok = ok && v->size() == n;
  for (const auto* v : {&t.iu2, &t.iv2}) ok = ok && v->size() == rear_n;
  for (const auto* v : {&t.fu2, &t.fv2, &t.w2}) ok = ok && v->size() == rear_n;
  ok = ok && t.base.size() == pixels;
  if (!ok) return std::nullopt;
  fs::last_write_time(path, fs::file_time_type::clock::now(), ec);  // recently used
  return t;
}

void store_trace(const TraceCache& cache, const std::string& key, const TraceTables& tables) {
  if (key.empty()) return;
  std::error_code ec;
  fs::create_directories(cache.dir, ec);
  const fs::path path = entry_path(cache, key);
  const fs::path tmp = path.string() + ".tmp." + std::to_string(::getpid());
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f) return;
    f.write(kMagic, sizeof kMagic);
    const std::uint64_t key_size = key.size();
    f.write(reinterpret_cast<const char*>(&key_size), sizeof key_size);
    f.write(key.data(), static_cast<std::streamsize>(key.size()));
    const char rear = tables.has_rear ? 1 : 0;
    f.write(&rear, 1);
    each_table(tables, [&](const auto& v) { put(f, v); });
    if (!f.flush()) {
      fs::remove(tmp, ec);
      return;
    }
  }
  fs::rename(tmp, path, ec);
  if (ec) {
    fs::remove(tmp, ec);
    return;
  }
  trim(cache, path);
}

}  // namespace pmd::sim
