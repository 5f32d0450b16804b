#include <gtest/gtest.h>

#include "common/error.h"
#include "common/json_fields.h"

namespace racer {
namespace {

TEST(JsonFields, ReadsTypedFields) {
  const auto doc = nlohmann::json::parse(R"({"a": 1.5, "n": 3, "s": "x", "v": [1, 2]})");
  const JsonFields f{"m.json", ""};
  EXPECT_DOUBLE_EQ(f.number(doc, "a"), 1.5);
  EXPECT_EQ(f.integer(doc, "n"), 3);
  EXPECT_EQ(f.string(doc, "s"), "x");
  EXPECT_EQ(f.numbers(doc, "v"), (std::vector<double>{1, 2}));
}

TEST(JsonFields, ErrorsNameFileAndDottedPath) {
  const auto doc = nlohmann::json::parse(R"({"params": {"k1": "oops", "w": [1, "x"]}})");
  const JsonFields f = JsonFields{"m.json", ""}.child("params");
  try {
    (void)f.number(doc.at("params"), "k1");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "m.json");
    EXPECT_EQ(e.field(), "params.k1");
  }
  try {
    (void)f.numbers(doc.at("params"), "w");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "params.w[1]");
  }
  EXPECT_THROW((void)f.number(doc.at("params"), "missing"), InputError);
}

}  // namespace
}  // namespace racer
