// TLS, mutual TLS and bearer-token roles, with certificates made by openssl.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>

#include "hbrb/client/client.h"
#include "hbrb/server/server.h"
#include "hbrb/util/error.h"
#include "service_test_util.h"
#include "test_support.h"

namespace hbrb {
namespace {

using client::Client;
using client::ClientOptions;
using client::RpcError;
using server::Server;
using server::ServerOptions;

std::unique_ptr<Server> StartServer(ServerOptions options) {
  options.listen = "127.0.0.1:0";
  auto vocabulary = Vocabulary::FromSpec(testing::RandomTreeSpec(5, 2, 3), "random");
  auto server = std::make_unique<Server>(
      server::MakeServedVocabulary(vocabulary, VocabularyFormat::kNative, "test"), options,
      server::TrainerFunction{});
  server->Start();
  return server;
}

ClientOptions OptionsFor(const Server& server) {
  ClientOptions options;
  options.server = "127.0.0.1:" + std::to_string(server.port());
  options.deadline = std::chrono::milliseconds(5000);
  options.max_attempts = 1;
  return options;
}

// A CA, a server certificate for localhost / 127.0.0.1 and a client
// certificate, made with the openssl command line.
class Certificates {
 public:
  Certificates() {
    const std::string d = dir_.path().string();
    const std::string script =
        "set -e; cd '" + d +
        "'; "
        "openssl req -x509 -newkey rsa:2048 -nodes -keyout ca.key -out ca.pem -days 2 "
        "  -subj /CN=hbrb-test-ca 2>/dev/null; "
        "printf 'subjectAltName=DNS:localhost,IP:127.0.0.1\\n' > san.ext; "
        "openssl req -newkey rsa:2048 -nodes -keyout server.key -out server.csr "
        "  -subj /CN=localhost 2>/dev/null; "
        "openssl x509 -req -in server.csr -CA ca.pem -CAkey ca.key -CAcreateserial "
        "  -out server.pem -days 2 -extfile san.ext 2>/dev/null; "
        "openssl req -newkey rsa:2048 -nodes -keyout client.key -out client.csr "
        "  -subj /CN=hbrb-test-client 2>/dev/null; "
        "openssl x509 -req -in client.csr -CA ca.pem -CAkey ca.key -CAcreateserial "
        "  -out client.pem -days 2 2>/dev/null; "
        "openssl req -x509 -newkey rsa:2048 -nodes -keyout other.key -out other.pem -days 2 "
        "  -subj /CN=stranger 2>/dev/null";
    ok_ = std::system(("sh -c \"" + script + "\"").c_str()) == 0;
  }
  bool ok() const { return ok_; }
  std::string operator()(const char* name) const { return (dir_.path() / name).string(); }

 private:
  testing::TempDir dir_;
  bool ok_ = false;
};

bool HaveOpenssl() { return std::system("openssl version > /dev/null 2>&1") == 0; }

TEST(Tls, ServerCertificateIsVerified) {
  if (!HaveOpenssl()) GTEST_SKIP() << "openssl command not installed";
  Certificates certs;
  ASSERT_TRUE(certs.ok());
  ServerOptions options;
  options.tls_cert = certs("server.pem");
  options.tls_key = certs("server.key");
  auto server = StartServer(options);

  ClientOptions good = OptionsFor(*server);
  good.tls = true;
  good.tls_ca = certs("ca.pem");
  good.tls_server_name = "localhost";
  Client tls_client(good);
  EXPECT_EQ(tls_client.Info().k, 5);

  Client plain(OptionsFor(*server));
  EXPECT_EQ(CodeOf([&] { plain.Info(); }), grpc::StatusCode::UNAVAILABLE);

  ClientOptions wrong_ca = good;
  wrong_ca.tls_ca = certs("other.pem");
  Client untrusting(wrong_ca);
  EXPECT_EQ(CodeOf([&] { untrusting.Info(); }), grpc::StatusCode::UNAVAILABLE);
}

TEST(Tls, MutualTlsRequiresAClientCertificate) {
  if (!HaveOpenssl()) GTEST_SKIP() << "openssl command not installed";
  Certificates certs;
  ASSERT_TRUE(certs.ok());
  ServerOptions options;
  options.tls_cert = certs("server.pem");
  options.tls_key = certs("server.key");
  options.tls_client_ca = certs("ca.pem");
  auto server = StartServer(options);

  ClientOptions base = OptionsFor(*server);
  base.tls = true;
  base.tls_ca = certs("ca.pem");
  base.tls_server_name = "localhost";
  Client anonymous(base);
  EXPECT_NE(CodeOf([&] { anonymous.Info(); }), grpc::StatusCode::OK);

  ClientOptions stranger = base;
  stranger.tls_cert = certs("other.pem");
  stranger.tls_key = certs("other.key");
  Client self_signed(stranger);
  EXPECT_NE(CodeOf([&] { self_signed.Info(); }), grpc::StatusCode::OK);

  ClientOptions member = base;
  member.tls_cert = certs("client.pem");
  member.tls_key = certs("client.key");
  Client signed_client(member);
  EXPECT_EQ(signed_client.Info().k, 5);
}

TEST(Tls, MissingCertificateFilesStopStart) {
  ServerOptions options;
  options.tls_cert = "/nonexistent/server.pem";
  options.tls_key = "/nonexistent/server.key";
  EXPECT_THROW(StartServer(options), Error);
  ServerOptions half;
  half.tls_cert = "/nonexistent/server.pem";
  EXPECT_THROW(StartServer(half), Error);
}

TEST(Tokens, RolesAreEnforced) {
  ServerOptions options;
  options.tokens = server::TokenTable::Parse(
      "# test tokens\n"
      "reader-token read\n"
      "writer-token read,write\n"
      "trainer-token train\n"
      "\n"
      "admin-token admin\n",
      "tokens.txt");
  auto server = StartServer(options);
  auto as = [&](const std::string& token) {
    ClientOptions o = OptionsFor(*server);
    o.token = token;
    return std::make_unique<Client>(o);
  };
  const auto descriptors = testing::RandomDescriptors(20, 1);

  auto nobody = as("");
  EXPECT_EQ(CodeOf([&] { nobody->Info(); }), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_TRUE(nobody->Healthy());  // The health service needs no token.
  auto forger = as("forged");
  EXPECT_EQ(CodeOf([&] { forger->Transform(descriptors); }), grpc::StatusCode::UNAUTHENTICATED);

  auto reader = as("reader-token");
  EXPECT_EQ(CodeOf([&] { reader->Info(); }), grpc::StatusCode::OK);
  EXPECT_EQ(CodeOf([&] { reader->Transform(descriptors); }), grpc::StatusCode::OK);
  EXPECT_EQ(CodeOf([&] { reader->CreateDatabase("db"); }), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(CodeOf([&] { reader->ListJobs(); }), grpc::StatusCode::PERMISSION_DENIED);

  auto writer = as("writer-token");
  EXPECT_EQ(CodeOf([&] { writer->CreateDatabase("db"); }), grpc::StatusCode::OK);
  EXPECT_EQ(CodeOf([&] { writer->AddEntry("db", descriptors); }), grpc::StatusCode::OK);
  EXPECT_EQ(CodeOf([&] { reader->Query("db", descriptors); }), grpc::StatusCode::OK);
  EXPECT_EQ(CodeOf([&] { writer->DropDatabase("db"); }), grpc::StatusCode::PERMISSION_DENIED);

  auto trainer = as("trainer-token");
  EXPECT_EQ(CodeOf([&] { trainer->ListJobs(); }), grpc::StatusCode::OK);
  EXPECT_EQ(CodeOf([&] { trainer->ActivateVocabulary("job-1"); }),
            grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(CodeOf([&] { trainer->Info(); }), grpc::StatusCode::PERMISSION_DENIED);

  auto admin = as("admin-token");
  EXPECT_EQ(CodeOf([&] { admin->ActivateVocabulary("job-1"); }), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(CodeOf([&] { admin->DropDatabase("db"); }), grpc::StatusCode::OK);
}

TEST(Tokens, BadTokenFilesAreRejectedWithTheLine) {
  try {
    server::TokenTable::Parse("good read\nbad superuser\n", "t.txt");
    FAIL() << "accepted an unknown role";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("t.txt:2"), std::string::npos);
  }
  EXPECT_THROW(server::TokenTable::Parse("lonely\n", "t.txt"), Error);
  EXPECT_THROW(server::TokenTable::Parse("a read\na write\n", "t.txt"), Error);
  EXPECT_THROW(server::TokenTable::Parse("# nothing\n", "t.txt"), Error);
}

TEST(Addresses, LoopbackDetection) {
  EXPECT_TRUE(server::IsLoopbackAddress("127.0.0.1:50051"));
  EXPECT_TRUE(server::IsLoopbackAddress("localhost:1"));
  EXPECT_TRUE(server::IsLoopbackAddress("[::1]:50051"));
  EXPECT_FALSE(server::IsLoopbackAddress("0.0.0.0:50051"));
  EXPECT_FALSE(server::IsLoopbackAddress("[::]:50051"));
  EXPECT_FALSE(server::IsLoopbackAddress("10.1.2.3:50051"));
}

}  // namespace
}  // namespace hbrb
