// The one value grammar (parse.hpp) every reader uses: numbers, flags, lists. The same text is
// read the same way by the backend options as by the config file, tune and the --run script.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "nanoloop/hal/options.hpp"
#include "nanoloop/hal/parse.hpp"

namespace nanoloop::hal {
namespace {

TEST(Parse, NumbersAreSignedFiniteDecimals) {
  EXPECT_EQ(parse_finite("+1e-4"), 1e-4);  // the --run script refused this once
  EXPECT_EQ(parse_finite("-3"), -3.0);
  EXPECT_EQ(parse_finite(".5"), 0.5);
  for (const char* bad : {"", "+", "+-1", "++1", "1e-4m", " 1", "0x10", "1,5"})
    EXPECT_EQ(parse_decimal(bad).status, NumberStatus::kMalformed) << bad;
  for (const char* inf : {"nan", "inf", "-inf", "+inf", "infinity"})
    EXPECT_EQ(parse_decimal(inf).status, NumberStatus::kNotFinite) << inf;
  EXPECT_EQ(parse_decimal("1e999").status, NumberStatus::kOutOfRange);
  EXPECT_FALSE(parse_finite("nan"));
}

TEST(Parse, AFlagIsTrueOrFalse) {
  EXPECT_EQ(parse_bool("true"), true);
  EXPECT_EQ(parse_bool("false"), false);
  for (const char* bad : {"1", "0", "yes", "no", "on", "off", "True", ""})
    EXPECT_FALSE(parse_bool(bad)) << bad;
}

TEST(Parse, ListsAreTrimmedItems) {
  EXPECT_EQ(split(" 1, 2 ,3", ','), (std::vector<std::string_view>{"1", "2", "3"}));
  EXPECT_EQ(split("1,", ','), (std::vector<std::string_view>{"1", ""}));
}

// Backend options took yes/on/1 where the config file and tune take true or false only.
TEST(Parse, BackendOptionsReadTheSameGrammar) {
  Options o;
  o.set("a", "true");
  o.set("b", "on");
  o.set("c", "1");
  o.set("d", "+2.5e-3");
  const OptionReader r(o);
  EXPECT_TRUE(r.boolean("a", false));
  for (const char* k : {"b", "c"}) {
    try {
      (void)r.boolean(k, false);
      ADD_FAILURE() << k << " accepted";
    } catch (const OptionError& e) {
      EXPECT_NE(std::string(e.what()).find("is not a boolean (true or false)"), std::string::npos)
          << e.what();
    }
  }
  EXPECT_EQ(r.number("d", 0.0), 2.5e-3);
}

}  // namespace
}  // namespace nanoloop::hal
