// TLS on pmdd's TCP listener (docs/api.md "TLS") with a
// live pmdd of this build on 127.0.0.1 port 0 and "tls": true: the C++
// client pinned to the tool's certificate (by its file or its fingerprint)
// talks; a client without TLS, one pinned to another certificate and one
// checking another name are refused; the certificate pmdd made is the one
// openssl hashes to the fingerprint pmdd logs, its key is 0600 in a 0700
// directory, and a second start reuses it; a site's own certificate is
// used as given; bad keys, certificates and configs stop pmdd with one line
// naming the field. Second certificates come from the openssl CLI, an
// implementation independent of pmdd's.
#include <sys/stat.h>
#include <sys/wait.h>

#include <cstdio>
#include <fstream>
// GCC 12's libstdc++ <regex>, inlined at -O1 under -fsanitize=address
// (the asan preset), trips -Wmaybe-uninitialized inside std::function's
// move (GCC bug 105616): a false positive in the library, not in this
// file. Off for the whole file: the warning is reported where the library
// code is inlined, after the include.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <regex>
#include <vector>

#include <gtest/gtest.h>

#include "live_pmdd.hpp"
#include "pmd/client.hpp"

namespace {

namespace fs = std::filesystem;
using pmd::test::LiveOptions;
using pmd::test::LivePmdd;

constexpr const char* kTlsConfig = R"({"plc": false, "api": {"tcp": "127.0.0.1:0", "tls": true}})";

bool answers(const std::string& target) {
  pmd::ConnectOptions o;
  o.target = target;
  o.connect_timeout = std::chrono::milliseconds(500);
  return pmd::Client::connect(o).ok();
}

std::string read_bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// A shell command's exit status and its stdout and stderr together.
struct Shell {
  int status = -1;
  std::string out;
};
Shell run(const std::string& command) {
  Shell r;
  FILE* p = ::popen((command + " 2>&1").c_str(), "r");
  if (p == nullptr) return r;
  char buf[4096];
  std::size_t n = 0;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) r.out.append(buf, n);
  const int w = ::pclose(p);
  r.status = WIFEXITED(w) ? WEXITSTATUS(w) : -1;
  return r;
}

std::string quoted(const fs::path& p) { return "'" + p.string() + "'"; }

// The TLS listener's port, from "API on 127.0.0.1:0 (port N, TLS)".
int tls_port(const LivePmdd& d) {
  std::smatch m;
  const std::string log = d.log();
  if (!std::regex_search(log, m, std::regex(R"(API on 127\.0\.0\.1:0 \(port (\d+), TLS\))"))) return 0;
  return std::stoi(m[1]);
}

// "AB:CD:..." from pmdd's "API TLS certificate FILE: SHA256 AB:CD:...".
std::string logged_fingerprint(const std::string& log) {
  std::smatch m;
  if (!std::regex_search(log, m, std::regex(R"(API TLS certificate .*: SHA256 ((?:[0-9A-F]{2}:){31}[0-9A-F]{2}))"))) return {};
  return m[1];
}

// `openssl x509 -fingerprint -sha256`'s "AB:CD:..." of a certificate file.
std::string openssl_fingerprint(const fs::path& cert) {
  const Shell r = run("openssl x509 -noout -fingerprint -sha256 -in " + quoted(cert));
  const auto eq = r.out.find('=');
  if (r.status != 0 || eq == std::string::npos) return "openssl failed: " + r.out;
  std::string fp = r.out.substr(eq + 1);
  while (!fp.empty() && (fp.back() == '\n' || fp.back() == '\r')) fp.pop_back();
  return fp;
}

// A self-signed certificate for `name` with its key (0600), by openssl.
void openssl_certificate(const fs::path& cert, const fs::path& key, const std::string& name = "pmdd") {
  const Shell r = run("openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 30 -subj /CN=" + name +
                    " -addext subjectAltName=DNS:" + name + " -keyout " + quoted(key) + " -out " + quoted(cert));
  ASSERT_EQ(r.status, 0) << r.out;
  ::chmod(key.c_str(), 0600);
}

pmd::ConnectOptions tls_options(const LivePmdd& d, int port) {
  pmd::ConnectOptions o;
  o.target = "127.0.0.1:" + std::to_string(port);
  o.tokens_file = (d.state_dir() / "tokens").string();
  o.role = "viewer";
  o.tls_cert_file = (d.state_dir() / "tls" / "cert.pem").string();
  o.connect_timeout = std::chrono::milliseconds(2000);
  return o;
}

// A pmdd that is expected not to start: its exit status and output.
Shell start_refused(const fs::path& dir, const std::string& config) {
  fs::create_directories(dir);
  std::ofstream(dir / "config.json") << config;
  return run("timeout 20 " + quoted(PMD_PMDD) + " --config " + quoted(dir / "config.json") + " --state-dir " + quoted(dir / "state"));
}

struct TempDir {
  fs::path path;
  TempDir() {
    char tmpl[] = "/tmp/pmd-tls-XXXXXX";
    if (::mkdtemp(tmpl) == nullptr) throw std::runtime_error("mkdtemp failed");
    path = tmpl;
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

TEST(SdkTls, APinnedClientTalksOverTls) {
  LivePmdd pmdd(answers, LiveOptions{kTlsConfig, {}});
  ASSERT_TRUE(pmdd.ready()) << pmdd.log();
  const int port = tls_port(pmdd);
  ASSERT_GT(port, 0) << pmdd.log();

  auto c = pmd::Client::connect(tls_options(pmdd, port));
  ASSERT_TRUE(c.ok()) << c.error().describe();
  const auto& caps = (*c)->cached_info().capabilities();
  EXPECT_NE(std::find(caps.begin(), caps.end(), "tls"), caps.end()) << "GetInfo over TLS lists the capability tls";
  auto st = (*c)->status();  // a viewer's call: the token crossed the TLS connection
  ASSERT_TRUE(st.ok()) << st.error().describe();
  EXPECT_EQ((*c)->role(), "viewer");

  // The same pmdd on its Unix socket: no TLS there, and no capability.
  pmd::ConnectOptions local;
  local.target = pmdd.target();
  auto u = pmd::Client::connect(local);
  ASSERT_TRUE(u.ok()) << u.error().describe();
  const auto& ucaps = (*u)->cached_info().capabilities();
  EXPECT_EQ(std::find(ucaps.begin(), ucaps.end(), "tls"), ucaps.end());
}

TEST(SdkTls, AClientPinnedByFingerprintTalksAndAWrongFingerprintIsRefused) {
  LivePmdd pmdd(answers, LiveOptions{kTlsConfig, {}});
  ASSERT_TRUE(pmdd.ready()) << pmdd.log();
  const int port = tls_port(pmdd);
  const std::string fp = logged_fingerprint(pmdd.log());
  ASSERT_FALSE(fp.empty()) << pmdd.log();

  pmd::ConnectOptions o = tls_options(pmdd, port);
  o.tls_cert_file.clear();
  o.tls_fingerprint = "SHA256:" + fp;
  auto c = pmd::Client::connect(o);
  ASSERT_TRUE(c.ok()) << c.error().describe();
  ASSERT_TRUE((*c)->status().ok());

  std::string other = fp;
  other[0] = other[0] == 'A' ? 'B' : 'A';
  o.tls_fingerprint = other;
  o.connect_timeout = std::chrono::milliseconds(1000);
  auto refused = pmd::Client::connect(o);
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.error().grpc_code, 14) << refused.error().describe();

  o.tls_fingerprint = "SHA256:AB:CD";
  auto bad = pmd::Client::connect(o);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().field, "tls_fingerprint") << bad.error().describe();
}

TEST(SdkTls, NoTlsAnotherCertificateOrAnotherNameIsRefused) {
  LivePmdd pmdd(answers, LiveOptions{kTlsConfig, {}});
  ASSERT_TRUE(pmdd.ready()) << pmdd.log();
  const int port = tls_port(pmdd);
  ASSERT_GT(port, 0) << pmdd.log();

  pmd::ConnectOptions plain = tls_options(pmdd, port);
  plain.tls_cert_file.clear();
  plain.connect_timeout = std::chrono::milliseconds(1000);
  auto p = pmd::Client::connect(plain);
  ASSERT_FALSE(p.ok()) << "a client without TLS got through";
  EXPECT_EQ(p.error().grpc_code, 14) << p.error().describe();

  openssl_certificate(pmdd.dir() / "other.pem", pmdd.dir() / "other.key");
  pmd::ConnectOptions other = tls_options(pmdd, port);
  other.tls_cert_file = (pmdd.dir() / "other.pem").string();
  other.connect_timeout = std::chrono::milliseconds(1000);
  auto o = pmd::Client::connect(other);
  ASSERT_FALSE(o.ok()) << "a client pinned to another certificate got through";
  EXPECT_EQ(o.error().grpc_code, 14) << o.error().describe();
  EXPECT_NE(o.error().message.find("certificate"), std::string::npos) << o.error().describe();

  pmd::ConnectOptions name = tls_options(pmdd, port);
  name.tls_server_name = "not-pmdd";
  name.connect_timeout = std::chrono::milliseconds(1000);
  EXPECT_FALSE(pmd::Client::connect(name).ok()) << "the certificate's name is checked";

  pmd::ConnectOptions missing = tls_options(pmdd, port);
  missing.tls_cert_file = (pmdd.dir() / "nothing.pem").string();
  auto m = pmd::Client::connect(missing);
  ASSERT_FALSE(m.ok());
  EXPECT_EQ(m.error().field, "tls_cert_file") << m.error().describe();
}

TEST(SdkTls, TheCertificateIsMadeOnceWithA0600KeyAndItsFingerprintIsOpenssls) {
  TempDir dir;
  std::string cert_first, fp_first;
  {
    LivePmdd pmdd(answers, LiveOptions{kTlsConfig, dir.path});
    ASSERT_TRUE(pmdd.ready()) << pmdd.log();
    const fs::path tls = pmdd.state_dir() / "tls";
    fp_first = logged_fingerprint(pmdd.log());
    EXPECT_EQ(fp_first, openssl_fingerprint(tls / "cert.pem")) << pmdd.log();
    EXPECT_NE(pmdd.log().find("made a self-signed certificate"), std::string::npos);
    struct stat st{};
    ASSERT_EQ(::stat((tls / "key.pem").c_str(), &st), 0);
    EXPECT_EQ(st.st_mode & 07777, 0600u);
    ASSERT_EQ(::stat(tls.c_str(), &st), 0);
    EXPECT_EQ(st.st_mode & 07777, 0700u);
    EXPECT_FALSE(fs::exists(tls / "key.pem.tmp"));
    cert_first = read_bytes(tls / "cert.pem");

    // What the issue asks of the certificate, as openssl reads it.
    const Shell text = run("openssl x509 -noout -text -in " + quoted(tls / "cert.pem"));
    EXPECT_NE(text.out.find("Version: 3"), std::string::npos) << text.out;
    EXPECT_NE(text.out.find("Subject: CN = pmdd"), std::string::npos) << text.out;
    EXPECT_NE(text.out.find("DNS:pmdd, DNS:pmd-sim"), std::string::npos) << text.out;
    EXPECT_NE(text.out.find("ASN1 OID: prime256v1"), std::string::npos) << text.out;
    const Shell days = run("openssl x509 -noout -checkend " + std::to_string(9L * 365 * 86400) + " -in " + quoted(tls / "cert.pem"));
    EXPECT_EQ(days.status, 0) << "valid for more than 9 years: " << days.out;
    EXPECT_TRUE(pmdd.stop());
  }
  LivePmdd again(answers, LiveOptions{kTlsConfig, dir.path});
  ASSERT_TRUE(again.ready()) << again.log();
  EXPECT_EQ(read_bytes(again.state_dir() / "tls" / "cert.pem"), cert_first) << "a second start reuses the certificate";
  // The log is the second pmdd's (it rewrote the file): the same
  // fingerprint, and nothing made.
  EXPECT_EQ(logged_fingerprint(again.log()), fp_first) << again.log();
  EXPECT_EQ(again.log().find("made a self-signed certificate"), std::string::npos) << again.log();
}

TEST(SdkTls, ASitesOwnCertificateIsUsedAndNothingIsMade) {
  TempDir dir;
  openssl_certificate(dir.path / "site.pem", dir.path / "site.key", "tool7.fab.example");
  const std::string config = R"({"plc": false, "api": {"tcp": "127.0.0.1:0", "tls": {"cert": ")" + (dir.path / "site.pem").string() +
                             R"(", "key": ")" + (dir.path / "site.key").string() + R"("}}})";
  LivePmdd pmdd(answers, LiveOptions{config, dir.path / "run"});
  ASSERT_TRUE(pmdd.ready()) << pmdd.log();
  EXPECT_FALSE(fs::exists(pmdd.state_dir() / "tls")) << "nothing made for a site's own certificate";
  EXPECT_EQ(logged_fingerprint(pmdd.log()), openssl_fingerprint(dir.path / "site.pem")) << pmdd.log();
  pmd::ConnectOptions o = tls_options(pmdd, tls_port(pmdd));
  o.tls_cert_file = (dir.path / "site.pem").string();
  o.tls_server_name = "tool7.fab.example";
  auto c = pmd::Client::connect(o);
  ASSERT_TRUE(c.ok()) << c.error().describe();
  EXPECT_TRUE((*c)->status().ok());
}

// One line naming the field (and the file), and pmdd does not start.
void expect_refused(const Shell& r, const std::string& field, const std::string& also) {
  EXPECT_NE(r.status, 0) << r.out;
  EXPECT_NE(r.out.find(field + ": "), std::string::npos) << "names " << field << ": " << r.out;
  EXPECT_NE(r.out.find(also), std::string::npos) << "says " << also << ": " << r.out;
  EXPECT_EQ(r.out.find("pmdd ready"), std::string::npos) << r.out;
}

TEST(SdkTls, AKeyReadableByOthersIsRefusedNamingTheFile) {
  TempDir dir;
  const fs::path tls = dir.path / "state" / "tls";
  fs::create_directories(tls);
  openssl_certificate(tls / "cert.pem", tls / "key.pem");
  ::chmod((tls / "key.pem").c_str(), 0644);
  const Shell r = start_refused(dir.path, kTlsConfig);
  expect_refused(r, "api.tls.key", (tls / "key.pem").string() + ": the private key is mode 0644");
}

struct Case {
  std::string config, field, says;
};

std::string api(const std::string& inner) { return R"({"plc": false, "api": {)" + inner + "}}"; }

void expect_each_refused(const fs::path& dir, const std::vector<Case>& cases) {
  int n = 0;
  for (const Case& c : cases) {
    SCOPED_TRACE(c.config);
    expect_refused(start_refused(dir / std::to_string(n++), c.config), c.field, c.says);
  }
}

TEST(SdkTls, BadTlsValuesAreRefusedNamingTheField) {
  TempDir dir;
  const std::string d = dir.path.string();
  expect_each_refused(dir.path, {
      {api(R"("tcp": "0.0.0.0:0", "tls": false)"), "api.tls", "false is refused for a TCP address beyond loopback"},
      {api(R"("tcp": "127.0.0.1:0", "tls": "yes")"), "api.tls", "must be true, false or"},
      {api(R"("tcp": "127.0.0.1:0", "tls": {"cert": ")" + d + R"(/a.pem"})"), "api.tls.key", "missing"},
      {api(R"("tcp": "127.0.0.1:0", "tls": {"cert": ")" + d + R"(/a.pem", "key": ")" + d + R"(/a.key", "ca": 1})"), "api.tls.ca",
       "unknown key"},
  });
}

TEST(SdkTls, BadTlsFilesAreRefusedNamingTheFieldAndTheFile) {
  TempDir dir;
  openssl_certificate(dir.path / "a.pem", dir.path / "a.key");
  openssl_certificate(dir.path / "b.pem", dir.path / "b.key");
  std::ofstream(dir.path / "junk.pem") << "not a certificate\n";
  const std::string d = dir.path.string();
  expect_each_refused(dir.path, {
      {api(R"("tcp": "127.0.0.1:0", "tls": {"cert": ")" + d + R"(/a.pem", "key": ")" + d + R"(/none.key"})"), "api.tls.key",
       d + "/none.key: does not exist"},
      {api(R"("tcp": "127.0.0.1:0", "tls": {"cert": ")" + d + R"(/none.pem", "key": ")" + d + R"(/a.key"})"), "api.tls.cert",
       d + "/none.pem: does not exist"},
      {api(R"("tcp": "127.0.0.1:0", "tls": {"cert": ")" + d + R"(/junk.pem", "key": ")" + d + R"(/a.key"})"), "api.tls.cert",
       "not a PEM certificate"},
      {api(R"("tcp": "127.0.0.1:0", "tls": {"cert": ")" + d + R"(/a.pem", "key": ")" + d + R"(/b.key"})"), "api.tls.key",
       "is not the private key of " + d + "/a.pem"},
  });
}

}  // namespace
