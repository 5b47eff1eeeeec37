#include "tools/command_line.h"

#include <gtest/gtest.h>

namespace meshattn::tools {
namespace {

struct Parsed {
  std::string name = "default";
  int k = 128;
  int64_t bytes = 0;
  double seconds = 1.5;
  bool robust = false;
  std::vector<std::string> models;
};

CommandLine declare(Parsed& p) {
  CommandLine cl("prog", "MESH [options]", "Does things.");
  cl.option("name", &p.name, "a name");
  cl.option("k", &p.k, "eigenpairs");
  cl.option("max-bytes", &p.bytes, "a budget");
  cl.option("job-timeout", &p.seconds, "seconds");
  cl.flag("robust", &p.robust, "robust operators");
  cl.repeated("model", &p.models, "a model (repeatable)");
  cl.option("pose", static_cast<std::string*>(nullptr), "a pose");
  return cl;
}

TEST(CommandLine, ParsesEveryFormIntoTypedTargets) {
  Parsed p;
  CommandLine cl = declare(p);
  ASSERT_TRUE(cl.parse({"mesh.obj", "--name", "x", "--k=64", "--max_bytes", "1099511627776", "--job-timeout", "2.5",
                        "--robust", "--model", "a", "--model=b", "--pose", "0,1", "--", "--not-an-option"})
                  .ok());
  EXPECT_EQ(p.name, "x");
  EXPECT_EQ(p.k, 64);
  EXPECT_EQ(p.bytes, int64_t{1} << 40);
  EXPECT_DOUBLE_EQ(p.seconds, 2.5);
  EXPECT_TRUE(p.robust);
  EXPECT_EQ(p.models, (std::vector<std::string>{"a", "b"}));
  EXPECT_EQ(cl.positional(), (std::vector<std::string>{"mesh.obj", "--not-an-option"}));
  EXPECT_TRUE(cl.has("max-bytes"));
  EXPECT_TRUE(cl.has("job_timeout"));
  EXPECT_EQ(cl.value("pose"), "0,1");
  EXPECT_EQ(cl.value("robust"), "true");
  EXPECT_FALSE(cl.helpRequested());
}

TEST(CommandLine, DefaultsStayWhenAbsentAndFlagsTakeFalse) {
  Parsed p;
  p.robust = true;
  CommandLine cl = declare(p);
  ASSERT_TRUE(cl.parse({"--robust=false"}).ok());
  EXPECT_FALSE(p.robust);
  EXPECT_EQ(p.k, 128);
  EXPECT_EQ(p.name, "default");
  EXPECT_FALSE(cl.has("k"));
  EXPECT_EQ(cl.value("k"), "");
}

TEST(CommandLine, NamesTheProblem) {
  auto error = [](std::vector<std::string> args) {
    Parsed p;
    CommandLine cl = declare(p);
    const absl::Status s = cl.parse(args);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << s;
    return std::string(s.message());
  };
  EXPECT_EQ(error({"--kk", "3"}), "unknown option \"--kk\" (--help lists the options)");
  EXPECT_EQ(error({"--k", "twelve"}), "--k: \"twelve\" is not an integer");
  EXPECT_EQ(error({"--k=1.5"}), "--k: \"1.5\" is not an integer");
  EXPECT_EQ(error({"--max-bytes", "99999999999999999999"}), "--max-bytes: \"99999999999999999999\" is not an integer");
  EXPECT_EQ(error({"--job-timeout", "nan"}), "--job-timeout: \"nan\" is not a finite number");
  EXPECT_EQ(error({"--robust=yes"}), "--robust: \"yes\" is not true or false");
  EXPECT_EQ(error({"mesh", "--k"}), "--k needs a value (N)");
  EXPECT_EQ(error({std::string("--\x01\x02") + std::string(200, 'x')}).substr(0, 20), "unknown option \"--??");
}

TEST(CommandLine, HelpListsEveryOptionWithItsDefault) {
  Parsed p;
  CommandLine cl = declare(p);
  ASSERT_TRUE(cl.parse({"--help"}).ok());
  EXPECT_TRUE(cl.helpRequested());
  const std::string u = cl.usage();
  EXPECT_EQ(u.rfind("usage: prog MESH [options]\nDoes things.\n", 0), 0u) << u;
  EXPECT_NE(u.find("--k N"), std::string::npos);
  EXPECT_NE(u.find("eigenpairs (default 128)"), std::string::npos);
  EXPECT_NE(u.find("--job-timeout X"), std::string::npos);
  EXPECT_NE(u.find("seconds (default 1.5)"), std::string::npos);
  EXPECT_NE(u.find("--robust "), std::string::npos);
  EXPECT_NE(u.find("--help"), std::string::npos);
}

TEST(CommandLine, CustomOptionsReportTheirOwnErrors) {
  std::string seen;
  CommandLine cl("prog", "");
  cl.custom(
      "kind", "K",
      [&](std::string_view v) -> absl::Status {
        if (v != "a" && v != "b") return absl::InvalidArgumentError("is not a or b");
        seen = std::string(v);
        return absl::OkStatus();
      },
      "a kind", "a");
  EXPECT_EQ(cl.parse({"--kind", "c"}).message(), "--kind: is not a or b");
  EXPECT_TRUE(cl.parse({"--kind", "b"}).ok());
  EXPECT_EQ(seen, "b");
  EXPECT_NE(cl.usage().find("--kind K"), std::string::npos);
}

}  // namespace
}  // namespace meshattn::tools
