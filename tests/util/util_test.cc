// The shared mechanisms of util: byte codec, CRC-32C at every SIMD level,
// files, image listing and the thread pool.
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "hbrb/util/bytes.h"
#include "hbrb/util/crc32c.h"
#include "hbrb/util/error.h"
#include "hbrb/util/files.h"
#include "hbrb/util/histogram.h"
#include "hbrb/util/image_list.h"
#include "hbrb/util/simd.h"
#include "hbrb/util/thread_pool.h"
#include "test_support.h"

namespace hbrb {
namespace {

namespace fs = std::filesystem;
using testing::ErrorCodeOf;

TEST(ByteCodec, RoundTripsEveryFieldLittleEndian) {
  ByteWriter w;
  w.U8(0xAB);
  w.U16(0x1234);
  w.U32(0xDEADBEEF);
  w.I32(-7);
  w.U64(0x0102030405060708ull);
  w.F32(1.5f);
  w.F64(-2.25);
  w.SizedString("hello");
  ASSERT_EQ(w.size(), 1u + 2 + 4 + 4 + 8 + 4 + 8 + 4 + 5);
  // Little-endian on the wire whatever the field.
  EXPECT_EQ(w.bytes()[1], 0x34);
  EXPECT_EQ(w.bytes()[2], 0x12);
  EXPECT_EQ(w.bytes()[3], 0xEF);
  w.PatchU32(3, 0x01020304);
  const std::vector<std::uint8_t> bytes = w.Take();
  ByteReader r(bytes.data(), bytes.size(), "test");
  EXPECT_EQ(r.U8("u8"), 0xAB);
  EXPECT_EQ(r.U16("u16"), 0x1234);
  EXPECT_EQ(r.U32("u32"), 0x01020304u);
  EXPECT_EQ(r.I32("i32"), -7);
  EXPECT_EQ(r.U64("u64"), 0x0102030405060708ull);
  EXPECT_EQ(r.F32("f32"), 1.5f);
  EXPECT_EQ(r.F64("f64"), -2.25);
  EXPECT_EQ(r.SizedString("string"), "hello");
  EXPECT_EQ(r.remaining(), 0u);
  EXPECT_EQ(LoadLittleEndian<std::uint16_t>(bytes.data() + 1), 0x1234);
}

TEST(ByteCodec, TruncationNamesSourceOffsetAndField) {
  const std::vector<std::uint8_t> bytes = {1, 2, 3, 0xFF, 0xFF, 0xFF, 0x7F};
  ByteReader r(bytes.data(), bytes.size(), "snap.bin");
  r.Skip(3, "header");
  std::string message;
  // A length field that claims more bytes than there are is refused before
  // anything is allocated or read.
  EXPECT_EQ(ErrorCodeOf([&] { r.SizedString("metadata"); }, &message), ErrorCode::kCorrupt);
  EXPECT_NE(message.find("snap.bin: offset 7"), std::string::npos) << message;
  EXPECT_NE(message.find("metadata"), std::string::npos) << message;
  ByteReader empty(nullptr, 0, "empty");
  EXPECT_EQ(ErrorCodeOf([&] { empty.U64("id"); }, &message), ErrorCode::kCorrupt);
  EXPECT_NE(message.find("empty: offset 0: truncated in id"), std::string::npos) << message;
}

TEST(Crc32c, KnownVectorAtEveryLevelTheMachineHas) {
  const std::string check = "123456789";
  EXPECT_EQ(Crc32cScalar(check.data(), check.size()), 0xE3069283u);
  std::vector<std::uint8_t> data(100003);
  for (std::size_t i = 0; i < data.size(); ++i) data[i] = static_cast<std::uint8_t>(i * 131 + 7);
  const std::uint32_t reference = Crc32cScalar(data.data(), data.size());
  for (SimdLevel level : {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512}) {
    if (!CpuSupports(level)) continue;
    SCOPED_TRACE(SimdLevelName(level));
    EXPECT_EQ(Crc32c(check.data(), check.size(), 0, level), 0xE3069283u);
    EXPECT_EQ(Crc32c(data.data(), data.size(), 0, level), reference);
    // Continuing from a partial CRC equals one pass, at any split.
    for (std::size_t split : {std::size_t{0}, std::size_t{1}, std::size_t{7}, std::size_t{4096}}) {
      const std::uint32_t head = Crc32c(data.data(), split, 0, level);
      EXPECT_EQ(Crc32c(data.data() + split, data.size() - split, head, level), reference);
    }
  }
}

TEST(Files, AtomicWriteThenReadBack) {
  testing::TempDir dir;
  const std::string path = (dir.path() / "blob").string();
  const std::string payload = "payload bytes";
  WriteFileAtomically(path, payload.data(), payload.size());
  const std::vector<std::uint8_t> back = ReadFileBytes(path);
  EXPECT_EQ(std::string(back.begin(), back.end()), payload);
  // No temporary is left beside it.
  std::size_t files = 0;
  for (const auto& entry : fs::directory_iterator(dir.path())) {
    (void)entry;
    ++files;
  }
  EXPECT_EQ(files, 1u);
  std::string message;
  EXPECT_EQ(ErrorCodeOf([&] { ReadFileBytes((dir.path() / "missing").string()); }, &message),
            ErrorCode::kNotFound);
  EXPECT_NE(message.find("missing"), std::string::npos) << message;
  EXPECT_EQ(ErrorCodeOf([&] { ReadFileBytes(dir.path().string()); }, &message), ErrorCode::kIo);
  EXPECT_EQ(
      ErrorCodeOf([&] { WriteFileAtomically((dir.path() / "no/such/dir/f").string(), "x", 1); },
                  &message),
      ErrorCode::kNotFound);
}

TEST(Files, OwnStateIsOwnerOnlyAndUserFilesFollowTheUmask) {
  testing::TempDir dir;
  const mode_t saved = ::umask(022);
  const std::string state = (dir.path() / "state").string();
  const std::string shared = (dir.path() / "shared").string();
  WriteFileAtomically(state, "x", 1);
  WriteFileAtomically(shared, "x", 1, FileAccess::kUmask);
  ::umask(027);
  const std::string group = (dir.path() / "group").string();
  WriteFileAtomically(group, "x", 1, FileAccess::kUmask);
  ::umask(saved);
  const auto mode = [](const std::string& path) {
    return fs::status(path).permissions() & fs::perms::all;
  };
  using P = fs::perms;
  EXPECT_EQ(mode(state), P::owner_read | P::owner_write);
  EXPECT_EQ(mode(shared), P::owner_read | P::owner_write | P::group_read | P::others_read);
  EXPECT_EQ(mode(group), P::owner_read | P::owner_write | P::group_read);
}

TEST(ImageList, NaturalOrder) {
  std::vector<std::string> names = {"10.png", "9.png", "a/2.png", "a/10.png",
                                    "09.png", "1.png", "b.png",   "a/1b.png"};
  std::sort(names.begin(), names.end(), NaturalLess);
  EXPECT_EQ(names, (std::vector<std::string>{"1.png", "9.png", "09.png", "10.png", "a/1b.png",
                                             "a/2.png", "a/10.png", "b.png"}));
  EXPECT_FALSE(NaturalLess("5.png", "5.png"));
}

TEST(ImageList, OneExtensionSetOneOrderRecursive) {
  testing::TempDir dir;
  fs::create_directories(dir.path() / "seq" / "sub");
  for (const char* name : {"seq/10.PNG", "seq/9.jpg", "seq/2.webp", "seq/sub/1.tiff",
                           "seq/notes.txt", "seq/8.jpeg.bak"}) {
    std::ofstream(dir.path() / name) << "x";
  }
  const std::string seq = (dir.path() / "seq").string();
  const std::vector<std::string> images = ListImages({seq});
  ASSERT_EQ(images.size(), 4u);
  EXPECT_EQ(fs::path(images[0]).filename(), "2.webp");
  EXPECT_EQ(fs::path(images[1]).filename(), "9.jpg");
  EXPECT_EQ(fs::path(images[2]).filename(), "10.PNG");
  EXPECT_EQ(fs::path(images[3]).filename(), "1.tiff");
  EXPECT_TRUE(IsImageFile("x.BMP"));
  EXPECT_FALSE(IsImageFile("x.txt"));
  EXPECT_FALSE(IsImageFile("png"));
  // A list keeps its order and resolves relative paths from its folder.
  const fs::path list = dir.path() / "list.txt";
  std::ofstream(list) << "# frames\nseq/10.PNG\n\n  seq/9.jpg\n";
  EXPECT_EQ(ListImages({list.string()}),
            (std::vector<std::string>{(dir.path() / "seq/10.PNG").string(),
                                      (dir.path() / "seq/9.jpg").string()}));
  std::string message;
  EXPECT_EQ(ErrorCodeOf([&] { ListImages({(dir.path() / "nothing").string()}); }, &message),
            ErrorCode::kNotFound);
  fs::create_directory(dir.path() / "empty");
  EXPECT_EQ(ErrorCodeOf([&] { ListImages({(dir.path() / "empty").string()}); }, &message),
            ErrorCode::kNotFound);
  EXPECT_NE(message.find(".webp"), std::string::npos) << message;
}

TEST(ThreadPool, RunsEveryIndexOnceAndRethrowsTheFirstError) {
  ThreadPool pool(3);
  EXPECT_EQ(pool.size(), 3);
  std::vector<std::atomic<int>> hits(1000);
  pool.For(hits.size(), [&](std::size_t i) { hits[i].fetch_add(1); });
  for (const auto& hit : hits) EXPECT_EQ(hit.load(), 1);
  EXPECT_THROW(pool.For(100,
                        [](std::size_t i) {
                          if (i == 42) throw std::runtime_error("task 42");
                        }),
               std::runtime_error);
  // Still usable after a failed run.
  std::atomic<int> count{0};
  pool.For(10, [&](std::size_t) { count.fetch_add(1); });
  EXPECT_EQ(count.load(), 10);
}

constexpr std::array<double, 3> kTestBounds = {1, 2, 4};

TEST(AtomicHistogram, AValueLandsInTheFirstBucketWhoseBoundIsAtLeastIt) {
  AtomicHistogram<kTestBounds> histogram;
  for (double value : {0.0, 1.0, 1.5, 2.0, 3.0, 4.0, 4.5, 100.0}) histogram.Record(value);
  const auto snapshot = histogram.Read();
  EXPECT_EQ(snapshot.buckets, (std::array<std::uint64_t, 4>{2, 2, 2, 2}));
  EXPECT_EQ(snapshot.count, 8u);
  EXPECT_DOUBLE_EQ(snapshot.sum, 116.0);
}

TEST(AtomicHistogram, ConcurrentRecordsAreAllCounted) {
  AtomicHistogram<kTestBounds> histogram;
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&histogram, t] {
      for (int i = 0; i < 10000; ++i) histogram.Record(static_cast<double>((i + t) % 6));
    });
  }
  for (std::thread& thread : threads) thread.join();
  const auto snapshot = histogram.Read();
  EXPECT_EQ(snapshot.count, 40000u);
  // Values 0..5 cycle: 0,1 -> bucket 0; 2 -> 1; 3,4 -> 2; 5 -> +Inf.
  EXPECT_NEAR(static_cast<double>(snapshot.buckets[0]), 40000.0 * 2 / 6, 8);
  EXPECT_NEAR(static_cast<double>(snapshot.buckets[3]), 40000.0 / 6, 8);
  EXPECT_NEAR(snapshot.sum, 40000.0 * 2.5, 40);
}

}  // namespace
}  // namespace hbrb
