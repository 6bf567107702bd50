#include "tls_pin.hpp"

#include <array>
#include <cstdint>
#include <cstring>

namespace pmd::detail {
namespace {

// FIPS 180-4, section 4.2.2: the first 32 bits of the fractional parts of
// the cube roots of the first 64 primes.
constexpr std::array<std::uint32_t, 64> kRound = {
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5, 0xd807aa98, 0x12835b01, 0x243185be,
    0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174, 0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa,
    0x5cb0a9dc, 0x76f988da, 0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967, 0x27b70a85,
    0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85, 0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3,
    0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070, 0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f,
    0x682e6ff3, 0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2};

constexpr std::uint32_t rotr(std::uint32_t x, int n) { return (x >> n) | (x << (32 - n)); }

void compress(std::array<std::uint32_t, 8>& h, const unsigned char* block) {
  std::uint32_t w[64];
  for (int i = 0; i < 16; ++i)
    w[i] = std::uint32_t(block[4 * i]) << 24 | std::uint32_t(block[4 * i + 1]) << 16 | std::uint32_t(block[4 * i + 2]) << 8 |
           std::uint32_t(block[4 * i + 3]);
  for (int i = 16; i < 64; ++i) {
    const std::uint32_t s0 = rotr(w[i - 15], 7) ^ rotr(w[i - 15], 18) ^ (w[i - 15] >> 3);
    const std::uint32_t s1 = rotr(w[i - 2], 17) ^ rotr(w[i - 2], 19) ^ (w[i - 2] >> 10);
    w[i] = w[i - 16] + s0 + w[i - 7] + s1;
  }
  std::uint32_t a = h[0], b = h[1], c = h[2], d = h[3], e = h[4], f = h[5], g = h[6], k = h[7];
  for (int i = 0; i < 64; ++i) {
    const std::uint32_t t1 = k + (rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25)) + ((e & f) ^ (~e & g)) + kRound[i] + w[i];
    const std::uint32_t t2 = (rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
    k = g;
    g = f;
    f = e;
    e = d + t1;
    d = c;
    c = b;
    b = a;
    a = t1 + t2;
  }
  h[0] += a, h[1] += b, h[2] += c, h[3] += d, h[4] += e, h[5] += f, h[6] += g, h[7] += k;
}

int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

int base64_value(char c) {
  if (c >= 'A' && c <= 'Z') return c - 'A';
  if (c >= 'a' && c <= 'z') return c - 'a' + 26;
  if (c >= '0' && c <= '9') return c - '0' + 52;
  if (c == '+') return 62;
  if (c == '/') return 63;
  return -1;
}

// The base64 body between PEM armour lines, decoded; empty when malformed.
std::string base64_decode(std::string_view text) {
  std::string out;
  std::uint32_t acc = 0;
  int bits = 0;
  for (char c : text) {
    if (c == '=' || c == '\n' || c == '\r' || c == ' ' || c == '\t') continue;
    const int v = base64_value(c);
    if (v < 0) return {};
    acc = (acc << 6) | static_cast<std::uint32_t>(v);
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out += static_cast<char>((acc >> bits) & 0xff);
    }
  }
  return out;
}

class PinVerifier final : public grpc::experimental::ExternalCertificateVerifier {
 public:
  explicit PinVerifier(std::string hex) : want_(std::move(hex)) {}

  // Synchronous: the hash of one certificate needs no other thread.
  bool Verify(grpc::experimental::TlsCustomVerificationCheckRequest* request, std::function<void(grpc::Status)>,
              grpc::Status* sync_status) override {
    const grpc::string_ref pem = request->peer_cert();
    const std::string got = pem_certificate_sha256(std::string_view(pem.data(), pem.size()));
    if (got == want_)
      *sync_status = grpc::Status::OK;
    else
      *sync_status = grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                                  "the server's certificate is SHA256 " + (got.empty() ? std::string("(none)") : pretty_fingerprint(got)) +
                                      ", not the pinned SHA256 " + pretty_fingerprint(want_));
    return true;
  }
  void Cancel(grpc::experimental::TlsCustomVerificationCheckRequest*) override {}

 private:
  std::string want_;
};

}  // namespace

std::string sha256_hex(std::string_view bytes) {
  std::array<std::uint32_t, 8> h = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  const std::size_t n = bytes.size();
  std::size_t i = 0;
  for (; i + 64 <= n; i += 64) compress(h, p + i);
  // The tail, a 1 bit, zeros, and the length in bits (big-endian) at the
  // end of the last block: one block, or two when the tail is 56 or more.
  unsigned char last[128] = {};
  const std::size_t tail = n - i;
  std::memcpy(last, p + i, tail);
  last[tail] = 0x80;
  const std::size_t blocks = tail < 56 ? 1 : 2;
  const std::uint64_t bit_length = static_cast<std::uint64_t>(n) * 8;
  for (int b = 0; b < 8; ++b) last[blocks * 64 - 1 - b] = static_cast<unsigned char>(bit_length >> (8 * b));
  for (std::size_t b = 0; b < blocks; ++b) compress(h, last + 64 * b);
  static constexpr char kHex[] = "0123456789abcdef";
  std::string s;
  for (std::uint32_t word : h)
    for (int shift = 28; shift >= 0; shift -= 4) s += kHex[(word >> shift) & 15];
  return s;
}

std::string normalize_fingerprint(std::string_view text) {
  std::string t(text);
  for (char& c : t) c = static_cast<char>(c >= 'A' && c <= 'Z' ? c - 'A' + 'a' : c);
  std::string_view v = t;
  if (v.rfind("sha256", 0) == 0) v.remove_prefix(6);
  if (v.rfind(" fingerprint=", 0) == 0) v.remove_prefix(13);
  if (!v.empty() && (v[0] == ':' || v[0] == ' ' || v[0] == '=')) v.remove_prefix(1);
  std::string hex;
  for (std::size_t k = 0; k < v.size(); ++k) {
    if (v[k] == ':') {
      // Colons only between pairs of digits.
      if (hex.empty() || hex.size() % 2 != 0 || k + 1 == v.size()) return {};
      continue;
    }
    if (hex_value(v[k]) < 0) return {};
    hex += v[k];
  }
  return hex.size() == 64 ? hex : std::string();
}

std::string pretty_fingerprint(std::string_view hex) {
  std::string s;
  for (std::size_t i = 0; i < hex.size(); ++i) {
    if (i > 0 && i % 2 == 0) s += ':';
    s += static_cast<char>(hex[i] >= 'a' && hex[i] <= 'f' ? hex[i] - 'a' + 'A' : hex[i]);
  }
  return s;
}

std::string pem_certificate_sha256(std::string_view pem) {
  constexpr std::string_view kBegin = "-----BEGIN CERTIFICATE-----", kEnd = "-----END CERTIFICATE-----";
  const auto b = pem.find(kBegin);
  if (b == std::string_view::npos) return {};
  const auto body = b + kBegin.size();
  const auto e = pem.find(kEnd, body);
  if (e == std::string_view::npos) return {};
  const std::string der = base64_decode(pem.substr(body, e - body));
  return der.empty() ? std::string() : sha256_hex(der);
}

std::shared_ptr<grpc::experimental::CertificateVerifier> fingerprint_verifier(std::string hex) {
  return grpc::experimental::ExternalCertificateVerifier::Create<PinVerifier>(std::move(hex));
}

}  // namespace pmd::detail
