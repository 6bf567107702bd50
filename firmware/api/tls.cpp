#include "api/tls.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <memory>

#include <openssl/bio.h>
#include <openssl/bn.h>
#include <openssl/err.h>
#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/rand.h>
#include <openssl/x509.h>
#include <openssl/x509v3.h>

#include "json/json_fields.hpp"

namespace pmd::api {
namespace fs = std::filesystem;

namespace {

constexpr const char* kCertField = "api.tls.cert";
constexpr const char* kKeyField = "api.tls.key";
// Ten years: the tool's life between re-installs; a pinned certificate that
// expired would lock every client out of a tool that works.
constexpr long kValidDays = 3653;

template <class T, void (*F)(T*)>
struct Free {
  void operator()(T* p) const { F(p); }
};
using Pkey = std::unique_ptr<EVP_PKEY, Free<EVP_PKEY, EVP_PKEY_free>>;
using Cert = std::unique_ptr<X509, Free<X509, X509_free>>;
using Bio = std::unique_ptr<BIO, Free<BIO, BIO_free_all>>;
using Bignum = std::unique_ptr<BIGNUM, Free<BIGNUM, BN_free>>;
using Extension = std::unique_ptr<X509_EXTENSION, Free<X509_EXTENSION, X509_EXTENSION_free>>;

// OpenSSL's queued reason, cleared so that it is not reported twice.
std::string ssl_error() {
  const unsigned long e = ERR_get_error();
  ERR_clear_error();
  if (e == 0) return "unknown OpenSSL error";
  char buf[256];
  ERR_error_string_n(e, buf, sizeof buf);
  return buf;
}

Error file_error(const char* field, const fs::path& file, const std::string& why, ErrorCode code = ErrorCode::kInvalidArgument) {
  return Error{code, field, file.string() + ": " + why};
}

std::string mode_text(mode_t mode) {
  char s[8];
  std::snprintf(s, sizeof s, "%04o", static_cast<unsigned>(mode & 07777));
  return s;
}

// Letters, digits, '-' and '.' in labels of 1 .. 63: what a SAN dNSName may
// hold; a tool id that is not one stays out of the certificate.
bool dns_name(const std::string& s) {
  if (s.empty() || s.size() > 253 || s.front() == '.' || s.back() == '.' || s.front() == '-') return false;
  std::size_t label = 0;
  for (char c : s) {
    if (c == '.') {
      if (label == 0) return false;
      label = 0;
      continue;
    }
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '-';
    if (!ok || ++label > 63) return false;
  }
  return true;
}

// --- making an identity

Expected<Pkey> make_key() {
  Pkey key(EVP_PKEY_Q_keygen(nullptr, nullptr, "EC", "P-256"));
  if (!key) return Error{ErrorCode::kInternal, "api.tls", "cannot make an EC P-256 key: " + ssl_error()};
  return key;
}

Status add_extension(X509* cert, int nid, const std::string& value) {
  X509V3_CTX ctx;
  X509V3_set_ctx_nodb(&ctx);
  X509V3_set_ctx(&ctx, cert, cert, nullptr, nullptr, 0);
  Extension ext(X509V3_EXT_conf_nid(nullptr, &ctx, nid, value.c_str()));
  if (!ext || X509_add_ext(cert, ext.get(), -1) != 1)
    return Error{ErrorCode::kInternal, "api.tls", std::string("cannot add ") + OBJ_nid2sn(nid) + ": " + ssl_error()};
  return Status::Ok();
}

// A random positive 128-bit serial (RFC 5280: unique per issuer, at most 20
// bytes; random, since a self-signed issuer keeps no counter).
Status set_random_serial(X509* cert) {
  unsigned char bytes[16];
  if (RAND_bytes(bytes, sizeof bytes) != 1) return Error{ErrorCode::kInternal, "api.tls", "no random serial: " + ssl_error()};
  bytes[0] = static_cast<unsigned char>((bytes[0] & 0x7f) | 0x40);  // positive, and 16 bytes long
  Bignum bn(BN_bin2bn(bytes, sizeof bytes, nullptr));
  if (!bn || BN_to_ASN1_INTEGER(bn.get(), X509_get_serialNumber(cert)) == nullptr)
    return Error{ErrorCode::kInternal, "api.tls", "cannot set the serial: " + ssl_error()};
  return Status::Ok();
}

Expected<Cert> make_certificate(EVP_PKEY* key, const std::string& tool_id) {
  Cert cert(X509_new());
  if (!cert) return Error{ErrorCode::kInternal, "api.tls", "out of memory"};
  X509* x = cert.get();
  PMD_TRY(set_random_serial(x));
  X509_NAME* name = X509_get_subject_name(x);
  // An hour back: a client whose clock is a little behind the tool's still
  // finds the certificate valid.
  const bool ok = X509_set_version(x, X509_VERSION_3) == 1 && X509_gmtime_adj(X509_getm_notBefore(x), -3600) != nullptr &&
                  X509_time_adj_ex(X509_getm_notAfter(x), static_cast<int>(kValidDays), 0, nullptr) != nullptr &&
                  X509_set_pubkey(x, key) == 1 &&
                  X509_NAME_add_entry_by_txt(name, "CN", MBSTRING_ASC, reinterpret_cast<const unsigned char*>("pmdd"), -1, -1, 0) == 1 &&
                  X509_set_issuer_name(x, name) == 1;
  if (!ok) return Error{ErrorCode::kInternal, "api.tls", "cannot fill the certificate: " + ssl_error()};
  std::string san = "DNS:pmdd";
  if (tool_id != "pmdd" && dns_name(tool_id)) san += ",DNS:" + tool_id;
  // A server's end-entity certificate: clients trust exactly this one, so it
  // must not be able to vouch for others (CA:FALSE).
  PMD_TRY(add_extension(x, NID_basic_constraints, "critical,CA:FALSE"));
  PMD_TRY(add_extension(x, NID_key_usage, "critical,digitalSignature"));
  PMD_TRY(add_extension(x, NID_ext_key_usage, "serverAuth"));
  PMD_TRY(add_extension(x, NID_subject_key_identifier, "hash"));
  PMD_TRY(add_extension(x, NID_subject_alt_name, san));
  if (X509_sign(x, key, EVP_sha256()) <= 0) return Error{ErrorCode::kInternal, "api.tls", "cannot sign the certificate: " + ssl_error()};
  return cert;
}

std::string bio_text(BIO* bio) {
  char* data = nullptr;
  const long n = BIO_get_mem_data(bio, &data);
  return n > 0 ? std::string(data, static_cast<std::size_t>(n)) : std::string();
}

Expected<std::string> key_pem(EVP_PKEY* key) {
  Bio bio(BIO_new(BIO_s_mem()));
  if (!bio || PEM_write_bio_PrivateKey(bio.get(), key, nullptr, nullptr, 0, nullptr, nullptr) != 1)
    return Error{ErrorCode::kInternal, "api.tls", "cannot write the key as PEM: " + ssl_error()};
  return bio_text(bio.get());
}

Expected<std::string> cert_pem(X509* cert) {
  Bio bio(BIO_new(BIO_s_mem()));
  if (!bio || PEM_write_bio_X509(bio.get(), cert) != 1)
    return Error{ErrorCode::kInternal, "api.tls", "cannot write the certificate as PEM: " + ssl_error()};
  return bio_text(bio.get());
}

// Durable and whole or not at all: temp name, fsync, rename, fsync of the
// directory (DESIGN.md "Persistence"). `mode` is set with fchmod, so the
// process's umask cannot widen or narrow it.
Status write_atomic(const char* field, const fs::path& path, const std::string& text, mode_t mode) {
  const fs::path tmp = path.string() + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC | O_NOFOLLOW, 0600);
  if (fd < 0) return file_error(field, tmp, std::strerror(errno), ErrorCode::kIo);
  const bool ok = ::fchmod(fd, mode) == 0 && ::write(fd, text.data(), text.size()) == static_cast<ssize_t>(text.size()) && ::fsync(fd) == 0;
  const int e = errno;
  ::close(fd);
  if (!ok || ::rename(tmp.c_str(), path.c_str()) != 0) {
    const int why = ok ? errno : e;
    ::unlink(tmp.c_str());
    return file_error(field, path, std::strerror(why), why == ENOSPC ? ErrorCode::kNoSpace : ErrorCode::kIo);
  }
  const fs::path dir = path.has_parent_path() ? path.parent_path() : fs::path(".");
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd >= 0) {
    ::fsync(dfd);
    ::close(dfd);
  }
  return Status::Ok();
}

// The key's directory, made 0700 if absent: nobody else may even list it.
Status make_directory(const fs::path& file) {
  if (!file.has_parent_path()) return Status::Ok();
  const fs::path dir = file.parent_path();
  if (::mkdir(dir.c_str(), 0700) != 0 && errno != EEXIST) return file_error(kKeyField, dir, std::strerror(errno), ErrorCode::kIo);
  return Status::Ok();
}

// The key first, the certificate last: a certificate on disk means its key
// is there too (a crash between the two leaves only a key, replaced on the
// next start).
Status create_identity(const TlsConfig& config, const std::string& tool_id) {
  PMD_TRY(make_directory(config.key_file));
  PMD_TRY(make_directory(config.cert_file));
  PMD_TRY_ASSIGN(Pkey key, make_key());
  PMD_TRY_ASSIGN(Cert cert, make_certificate(key.get(), tool_id));
  PMD_TRY_ASSIGN(std::string kp, key_pem(key.get()));
  PMD_TRY_ASSIGN(std::string cp, cert_pem(cert.get()));
  PMD_TRY(write_atomic(kKeyField, config.key_file, kp, 0600));
  return write_atomic(kCertField, config.cert_file, cp, 0644);
}

// --- reading an identity

Status check_key_mode(const fs::path& path) {
  struct stat st{};
  if (::stat(path.c_str(), &st) != 0) {
    const bool absent = errno == ENOENT;
    return file_error(kKeyField, path, absent ? "does not exist" : std::strerror(errno), absent ? ErrorCode::kNotFound : ErrorCode::kIo);
  }
  if (!S_ISREG(st.st_mode)) return file_error(kKeyField, path, "the private key must be a regular file");
  if ((st.st_mode & 077) != 0)
    return file_error(kKeyField, path,
                      "the private key is mode " + mode_text(st.st_mode) +
                          ": it must be readable by its owner only (chmod 600), or anyone on the tool could pose as it");
  return Status::Ok();
}

Expected<std::string> read_file(const char* field, const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return file_error(field, path, "does not exist", ErrorCode::kNotFound);
  auto text = read_text(path);
  if (!text.ok()) return file_error(field, path, text.error().reason, text.error().code);
  return std::move(*text);
}

// No passphrase prompt on pmdd's terminal: an encrypted key is refused.
int no_passphrase(char*, int, int, void*) { return -1; }

Expected<Pkey> parse_key(const fs::path& path, const std::string& pem) {
  Bio bio(BIO_new_mem_buf(pem.data(), static_cast<int>(pem.size())));
  Pkey key(bio ? PEM_read_bio_PrivateKey(bio.get(), nullptr, no_passphrase, nullptr) : nullptr);
  if (!key) {
    ERR_clear_error();
    return file_error(kKeyField, path, "not an unencrypted PEM private key", ErrorCode::kFormat);
  }
  return key;
}

Expected<Cert> parse_cert(const fs::path& path, const std::string& pem) {
  Bio bio(BIO_new_mem_buf(pem.data(), static_cast<int>(pem.size())));
  Cert cert(bio ? PEM_read_bio_X509(bio.get(), nullptr, nullptr, nullptr) : nullptr);
  if (!cert) {
    ERR_clear_error();
    return file_error(kCertField, path, "not a PEM certificate", ErrorCode::kFormat);
  }
  return cert;
}

std::string fingerprint_of(X509* cert) {
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int n = 0;
  if (X509_digest(cert, EVP_sha256(), md, &n) != 1) return {};
  static constexpr char kHex[] = "0123456789ABCDEF";
  std::string s;
  for (unsigned int i = 0; i < n; ++i) {
    if (i > 0) s += ':';
    s += kHex[md[i] >> 4];
    s += kHex[md[i] & 15];
  }
  return s;
}

}  // namespace

Expected<std::string> certificate_fingerprint(const std::string& pem) {
  PMD_TRY_ASSIGN(Cert cert, parse_cert("certificate", pem));
  return fingerprint_of(cert.get());
}

Expected<TlsIdentity> load_or_create_tls_identity(const TlsConfig& config, const std::string& tool_id) {
  TlsIdentity id;
  std::error_code ec;
  if (config.generate && !fs::exists(config.cert_file, ec)) {
    PMD_TRY(create_identity(config, tool_id));
    id.created = true;
  }
  PMD_TRY(check_key_mode(config.key_file));
  PMD_TRY_ASSIGN(id.cert_pem, read_file(kCertField, config.cert_file));
  PMD_TRY_ASSIGN(id.key_pem, read_file(kKeyField, config.key_file));
  PMD_TRY_ASSIGN(Cert cert, parse_cert(config.cert_file, id.cert_pem));
  PMD_TRY_ASSIGN(Pkey key, parse_key(config.key_file, id.key_pem));
  if (X509_check_private_key(cert.get(), key.get()) != 1) {
    ERR_clear_error();
    return file_error(kKeyField, config.key_file, "is not the private key of " + config.cert_file.string() + " (api.tls.cert)");
  }
  id.fingerprint = fingerprint_of(cert.get());
  if (id.fingerprint.empty()) return Error{ErrorCode::kInternal, kCertField, "cannot hash the certificate: " + ssl_error()};
  return id;
}

}  // namespace pmd::api
