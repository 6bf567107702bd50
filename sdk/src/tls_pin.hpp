// Pinning pmdd's TLS certificate by its SHA-256 fingerprint (docs/api.md
// "TLS"), for a client that holds the fingerprint pmdd logged rather than
// the certificate file. The SDK carries its own SHA-256 and PEM decoding so
// that it needs no crypto library beyond gRPC's (a host PC installs the SDK
// alone).
#pragma once

#include <memory>
#include <string>
#include <string_view>

#include <grpcpp/security/tls_certificate_verifier.h>

namespace pmd::detail {

// "SHA256:AB:CD:..", "SHA256 AB:CD:..", "sha256 Fingerprint=AB:..", "AB:CD:.."
// or 64 hex digits -> 64 lower-case hex digits; empty when it is none of these.
std::string normalize_fingerprint(std::string_view text);

// "AB:CD:..." of 64 hex digits (what pmdd and `openssl x509 -fingerprint` print).
std::string pretty_fingerprint(std::string_view hex);

// SHA-256 of `bytes`, 64 lower-case hex digits.
std::string sha256_hex(std::string_view bytes);

// SHA-256 of the DER of the first certificate in `pem`; empty when there is none.
std::string pem_certificate_sha256(std::string_view pem);

// A verifier that accepts the one certificate whose SHA-256 is `hex` (from
// normalize_fingerprint), whoever signed it: the pin is the whole check.
std::shared_ptr<grpc::experimental::CertificateVerifier> fingerprint_verifier(std::string hex);

}  // namespace pmd::detail
