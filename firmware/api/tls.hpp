// The TLS identity of pmdd's TCP listener (docs/api.md "TLS"): its certificate and private key, read from the config's files or
// made on first start, and the certificate's SHA-256 fingerprint that
// clients pin. This is the one file that includes OpenSSL's headers
// (tls.cpp); everything else sees PEM text and strings.
#pragma once

#include <filesystem>
#include <string>

#include "base/status.hpp"

namespace pmd::api {

// The config's "api.tls" (docs/config.md).
struct TlsConfig {
  bool enabled = false;
  // PEM files. Default <state-dir>/tls/cert.pem and key.pem.
  std::filesystem::path cert_file, key_file;
  // True for the default files: made (once) when the certificate is absent.
  // A site's own files ("tls": {"cert", "key"}) are never made or replaced.
  bool generate = true;
};

struct TlsIdentity {
  std::string cert_pem, key_pem;
  // "AB:CD:..": 32 bytes in upper-case hex, colon-separated, as
  // `openssl x509 -noout -fingerprint -sha256` prints them.
  std::string fingerprint;
  bool created = false;  // made by this start
};

// Reads the identity of `config`, making it first when config.generate and
// the certificate file is absent: an EC P-256 key and a self-signed X.509
// v3 certificate (CN "pmdd", SAN DNS "pmdd" and `tool_id` when that is a DNS
// name, 10 years, a random 128-bit serial), the key written 0600 (temp
// file, fsync, rename) into a 0700 directory. Refused, naming api.tls.cert
// or api.tls.key with the file: missing, unreadable, not PEM, a key
// readable or writable by group or others, a key that is not the
// certificate's.
Expected<TlsIdentity> load_or_create_tls_identity(const TlsConfig& config, const std::string& tool_id);

// The fingerprint of the first certificate in `pem` (the format above).
Expected<std::string> certificate_fingerprint(const std::string& pem);

}  // namespace pmd::api
