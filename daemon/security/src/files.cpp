#include "nanoloop/daemon/security/files.hpp"

#include <fmt/format.h>
#include <openssl/bio.h>
#include <openssl/err.h>
#include <openssl/pem.h>
#include <openssl/pkcs7.h>
#include <openssl/x509.h>
#include <openssl/x509_vfy.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <regex>
#include <sstream>

#include "nanoloop/daemon/security/network.hpp"
#include "nanoloop/daemon/security/xml_escape.hpp"

namespace nanoloop::daemon::security {

namespace fs = std::filesystem;

namespace {

constexpr std::size_t kMaxFileBytes = 1 << 20;  // far above any certificate or permissions file

struct BioFree {
  void operator()(BIO* b) const noexcept { BIO_free(b); }
};
struct X509Free {
  void operator()(X509* x) const noexcept { X509_free(x); }
};
struct KeyFree {
  void operator()(EVP_PKEY* k) const noexcept { EVP_PKEY_free(k); }
};
struct Pkcs7Free {
  void operator()(PKCS7* p) const noexcept { PKCS7_free(p); }
};
struct StoreFree {
  void operator()(X509_STORE* s) const noexcept { X509_STORE_free(s); }
};
using Bio = std::unique_ptr<BIO, BioFree>;
using Cert = std::unique_ptr<X509, X509Free>;
using Key = std::unique_ptr<EVP_PKEY, KeyFree>;
using Pkcs7 = std::unique_ptr<PKCS7, Pkcs7Free>;
using Store = std::unique_ptr<X509_STORE, StoreFree>;

std::string openssl_error() {
  const unsigned long e = ERR_get_error();
  ERR_clear_error();
  if (e == 0) return "no detail";
  char buf[256];
  ERR_error_string_n(e, buf, sizeof buf);
  return buf;
}

// The file's text, or the problem: missing, not a regular file, unreadable, too large.
std::string read_text(const std::string& path, std::string& problem) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) {
    problem = errno == ENOENT ? "missing" : fmt::format("cannot be read: {}", std::strerror(errno));
    return {};
  }
  if (!S_ISREG(st.st_mode)) {
    problem = "is not a regular file";
    return {};
  }
  if (static_cast<std::size_t>(st.st_size) > kMaxFileBytes) {
    problem = fmt::format("is {} bytes (at most {})", st.st_size, kMaxFileBytes);
    return {};
  }
  std::ifstream f(path, std::ios::binary);
  if (!f) {
    problem = fmt::format("cannot be read: {}", std::strerror(errno));
    return {};
  }
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

Cert read_cert(const std::string& text, std::string& problem) {
  if (text.find("-----BEGIN CERTIFICATE-----") == std::string::npos) {
    problem = "is not a PEM certificate (no -----BEGIN CERTIFICATE-----)";
    return nullptr;
  }
  Bio b(BIO_new_mem_buf(text.data(), static_cast<int>(text.size())));
  Cert c(PEM_read_bio_X509(b.get(), nullptr, nullptr, nullptr));
  if (!c) problem = fmt::format("is not a valid PEM certificate: {}", openssl_error());
  return c;
}

std::string subject_of(X509* c) {
  Bio b(BIO_new(BIO_s_mem()));
  // RFC 2253 without spaces after the commas: the form DDS Security compares.
  (void)X509_NAME_print_ex(b.get(), X509_get_subject_name(c), 0, XN_FLAG_RFC2253);
  char* data = nullptr;
  const long n = BIO_get_mem_data(b.get(), &data);
  return std::string(data, static_cast<std::size_t>(n));
}

std::string time_text(const ASN1_TIME* t) {
  Bio b(BIO_new(BIO_s_mem()));
  (void)ASN1_TIME_print(b.get(), t);
  char* data = nullptr;
  const long n = BIO_get_mem_data(b.get(), &data);
  return std::string(data, static_cast<std::size_t>(n));
}

// Validity at now_s: "" or the problem.
std::string validity_problem(X509* c, long long now_s) {
  std::time_t now = static_cast<std::time_t>(now_s);
  if (X509_cmp_time(X509_get0_notAfter(c), &now) <= 0)
    return fmt::format("expired on {}", time_text(X509_get0_notAfter(c)));
  if (X509_cmp_time(X509_get0_notBefore(c), &now) > 0)
    return fmt::format("is not valid before {}", time_text(X509_get0_notBefore(c)));
  return {};
}

std::string grant_subject(const std::string& text) {
  static const std::regex re("<subject_name>\\s*([^<]*?)\\s*</subject_name>");
  std::smatch m;
  if (!std::regex_search(text, m, re)) return {};
  std::string s = m[1].str();
  // XML escapes the tool writes (lab_ca.cpp).
  for (const auto& [from, to] : {std::pair<std::string, std::string>{"&lt;", "<"},
                                 {"&gt;", ">"},
                                 {"&quot;", "\""},
                                 {"&apos;", "'"},
                                 {"&amp;", "&"}}) {
    for (std::size_t at = 0; (at = s.find(from, at)) != std::string::npos; at += to.size())
      s.replace(at, from.size(), to);
  }
  return s;
}

// A signed (S/MIME) document: "" when `ca` signed it, else the problem.
std::string signature_problem(const std::string& text, X509* ca) {
  if (text.find("MIME-Version") == std::string::npos &&
      text.find("Content-Type") == std::string::npos)
    return "is not a signed S/MIME document (make it with `openssl smime -sign -text`, as "
           "`nanoloop security` does)";
  Bio in(BIO_new_mem_buf(text.data(), static_cast<int>(text.size())));
  BIO* content_raw = nullptr;
  Pkcs7 p(SMIME_read_PKCS7(in.get(), &content_raw));
  Bio content(content_raw);
  if (!p) return fmt::format("is not a signed S/MIME document: {}", openssl_error());
  Store store(X509_STORE_new());
  X509_STORE_add_cert(store.get(), ca);
  Bio out(BIO_new(BIO_s_mem()));
  // PKCS7_NOVERIFY: the signer need not chain for any purpose; it must be signed by ca (the
  // signer certificate inside is checked against it below).
  if (PKCS7_verify(p.get(), nullptr, store.get(), content.get(), out.get(), PKCS7_TEXT) != 1)
    return fmt::format("is not signed by the CA given with it: {}", openssl_error());
  return {};
}

long long unix_now() {
  return std::chrono::duration_cast<std::chrono::seconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::string file_uri(const std::string& path) {
  std::error_code ec;
  const fs::path abs = fs::absolute(path, ec);
  return "file:" + (ec ? path : abs.lexically_normal().string());
}

}  // namespace

SecurityFiles files_in(const std::string& dir) {
  const fs::path d(dir);
  return {(d / file::kIdentityCa).string(), (d / file::kCertificate).string(),
          (d / file::kPrivateKey).string(), (d / file::kPermissionsCa).string(),
          (d / file::kGovernance).string(), (d / file::kPermissions).string()};
}

std::vector<FileProblem> check_files(const SecurityFiles& f, long long now_s) {
  if (now_s == 0) now_s = unix_now();
  std::vector<FileProblem> out;
  auto bad = [&](const char* key, const std::string& path, const std::string& problem) {
    out.push_back({key, path, problem});
  };
  std::string p;
  // The two CAs and the certificate.
  Cert identity_ca, permissions_ca, cert;
  const std::pair<const char*, std::pair<const std::string*, Cert*>> certs[] = {
      {"identity-ca", {&f.identity_ca, &identity_ca}},
      {"certificate", {&f.certificate, &cert}},
      {"permissions-ca", {&f.permissions_ca, &permissions_ca}}};
  for (const auto& [key, where] : certs) {
    p.clear();
    const std::string text = read_text(*where.first, p);
    if (p.empty()) *where.second = read_cert(text, p);
    if (p.empty()) p = validity_problem(where.second->get(), now_s);
    if (!p.empty()) {
      bad(key, *where.first, p);
      where.second->reset();
    }
  }
  if (cert && identity_ca) {
    Key ca_key(X509_get_pubkey(identity_ca.get()));
    if (!ca_key || X509_verify(cert.get(), ca_key.get()) != 1)
      bad("certificate", f.certificate,
          fmt::format("is not signed by the identity CA {} ({}): a certificate of another lab?",
                      f.identity_ca, subject_of(identity_ca.get())));
  }
  // The private key: PEM, and the certificate's.
  p.clear();
  const std::string key_text = read_text(f.private_key, p);
  if (p.empty()) {
    if (key_text.find("PRIVATE KEY-----") == std::string::npos) {
      bad("private-key", f.private_key,
          "is not a PEM private key (no -----BEGIN ... PRIVATE KEY-----)");
    } else {
      Bio b(BIO_new_mem_buf(key_text.data(), static_cast<int>(key_text.size())));
      Key k(PEM_read_bio_PrivateKey(b.get(), nullptr, nullptr, nullptr));
      if (!k)
        bad("private-key", f.private_key,
            fmt::format("is not a readable PEM private key (encrypted keys are not supported): {}",
                        openssl_error()));
      else if (cert && X509_check_private_key(cert.get(), k.get()) != 1)
        bad("private-key", f.private_key,
            fmt::format("is not the key of the certificate {}", f.certificate));
    }
  } else {
    bad("private-key", f.private_key, p);
  }
  // Governance and permissions: signed by the permissions CA; the permissions' subject is the
  // certificate's.
  for (const auto& [key, path] :
       {std::pair<const char*, const std::string*>{"governance", &f.governance},
        {"permissions", &f.permissions}}) {
    p.clear();
    const std::string text = read_text(*path, p);
    if (p.empty() && permissions_ca) p = signature_problem(text, permissions_ca.get());
    if (p.empty() && std::string(key) == "permissions" && cert) {
      const std::string granted = grant_subject(text);
      const std::string subject = subject_of(cert.get());
      if (granted.empty())
        p = "grants no subject_name";
      else if (granted != subject)
        p = fmt::format(
            "grants subject '{}', not the certificate's '{}' ({}): the permissions of another "
            "identity?",
            granted, subject, f.certificate);
    }
    if (!p.empty()) bad(key, *path, p);
  }
  return out;
}

void require_files(const SecurityFiles& f) {
  const std::vector<FileProblem> ps = check_files(f);
  if (!ps.empty())
    throw SecurityError(
        fmt::format("{} {}: {}", ps.front().key, ps.front().path, ps.front().problem));
}

std::string certificate_subject(const std::string& pem_path) {
  std::string p;
  const std::string text = read_text(pem_path, p);
  Cert c;
  if (p.empty()) c = read_cert(text, p);
  if (!p.empty()) throw SecurityError(fmt::format("{}: {}", pem_path, p));
  return subject_of(c.get());
}

std::string permissions_subject(const std::string& p7s_path) {
  std::string p;
  const std::string text = read_text(p7s_path, p);
  if (!p.empty()) throw SecurityError(fmt::format("{}: {}", p7s_path, p));
  const std::string s = grant_subject(text);
  if (s.empty()) throw SecurityError(fmt::format("{}: grants no subject_name", p7s_path));
  return s;
}

std::string cyclone_security_xml(const SecurityFiles& f) {
  auto uri = [](const std::string& path) { return xml_escape(file_uri(path)); };
  // Plugin libraries unset: Debian's libddsc finds its own (libddsc0debian/).
  return fmt::format(
      "<CycloneDDS><Domain Id=\"any\"><Security>"
      "<Authentication><IdentityCA>{}</IdentityCA><IdentityCertificate>{}</IdentityCertificate>"
      "<PrivateKey>{}</PrivateKey></Authentication>"
      "<AccessControl><PermissionsCA>{}</PermissionsCA><Governance>{}</Governance>"
      "<Permissions>{}</Permissions></AccessControl>"
      "</Security></Domain></CycloneDDS>",
      uri(f.identity_ca), uri(f.certificate), uri(f.private_key), uri(f.permissions_ca),
      uri(f.governance), uri(f.permissions));
}

bool loopback_only(const std::string& cyclonedds_uri, std::string* why) {
  auto no = [why](const std::string& reason) {
    if (why != nullptr) *why = reason;
    return false;
  };
  NetworkConfig net;
  try {
    net = read_network_config(cyclonedds_uri);
  } catch (const SecurityError& e) {
    return no(e.what());
  }
  if (net.empty)
    return no(
        "no network config (CYCLONEDDS_URI unset): Cyclone picks a LAN interface and multicasts");
  if (net.autodetermine)
    return no("a NetworkInterface without name or address (autodetermine) picks a LAN interface");
  for (const std::string& i : net.interfaces)
    if (!loopback_address(i)) return no(fmt::format("it uses the interface {}", i));
  for (const std::string& p : net.peers)
    if (!loopback_address(p)) return no(fmt::format("it has the discovery peer {}", p));
  if (net.interfaces.empty())
    return no("it names no network interface: Cyclone picks a LAN interface");
  return true;
}

}  // namespace nanoloop::daemon::security
