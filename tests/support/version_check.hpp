#pragma once
// `BIN --version` prints "NAME VERSION (git REV)", REV naming the commit checked out now (or
// "unknown" outside a git checkout; "-dirty" for uncommitted changes). `run(cmd)` returns an
// object with `code` (exit status) and `out` (standard output), as the process tests' helpers do.

#include <gtest/gtest.h>

#include <string>

namespace nanoloop::test {

template <class Run>
void expect_version_names_the_checkout(const Run& run, const std::string& bin,
                                       const std::string& name, const std::string& version,
                                       const std::string& source_dir) {
  const auto r = run(bin + " --version");
  ASSERT_EQ(r.code, 0) << r.out;
  const std::string prefix = name + " " + version + " (git ";
  ASSERT_EQ(r.out.rfind(prefix, 0), 0u) << r.out;
  const std::size_t end = r.out.find(')', prefix.size());
  ASSERT_NE(end, std::string::npos) << r.out;
  std::string rev = r.out.substr(prefix.size(), end - prefix.size());
  const std::string git = "git -C " + source_dir + " ";
  const auto head = run(git + "rev-parse --verify -q HEAD");
  if (head.code != 0) {
    EXPECT_EQ(rev, "unknown") << "not a git checkout";
    return;
  }
  if (rev.ends_with("-dirty")) rev.resize(rev.size() - 6);
  // `git describe` output names a commit: the one checked out when it was built.
  const auto named = run(git + "rev-parse --verify -q '" + rev + "^{commit}'");
  EXPECT_EQ(named.code, 0) << rev;
  EXPECT_EQ(named.out, head.out) << "built from " << rev << ", checked out now " << head.out;
}

}  // namespace nanoloop::test
