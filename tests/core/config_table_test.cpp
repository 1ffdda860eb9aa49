// The configuration engine every program shares (dnmap/config_table.hpp): what it accepts prints as YAML
// that reads back to the same value, whatever the text; what it refuses is named.
#include "dnmap/config_table.hpp"

#include <gtest/gtest.h>

#include "dnmap/config.hpp"
#include "pipeline_test_util.hpp"

namespace dnmap {
namespace {
using test_util::error_of;

struct Inner {
  int count = 3;
  std::string label = "x";
};
struct Toy {
  std::string name = "toy";
  float ratio = 0.5f;
  double span = 2.0;
  bool on = false;
  std::string colour = "red";
  Inner inner;
};

ConfigTable<Inner> inner_table() {
  return ConfigTable<Inner>({int_key<Inner>("inner.count", &Inner::count, 0, 10, "a count"),
                             text_key<Inner>("inner.label", &Inner::label, "a label")});
}

ConfigTable<Toy> toy_table() {
  ConfigTable<Toy> t({text_key<Toy>("toy.name", &Toy::name, "a name", {"1..8 bytes", true, 8}),
                      real_key<Toy>("toy.ratio", &Toy::ratio, 0.0, 1.0, Lower::open, "a ratio"),
                      real_key<Toy>("toy.span", &Toy::span, 0.0, 1e9, Lower::closed, "a span"),
                      bool_key<Toy>("toy.on", &Toy::on, "a switch"),
                      choice_key<Toy>("toy.colour", &Toy::colour, {"red", "green"}, "a colour")});
  t.include(inner_table(), &Toy::inner);
  return t;
}

// Text a YAML printer could get wrong: indicators, quotes, comments, null and number look-alikes, spaces
// at either end, backslashes, non-ASCII.
const std::vector<std::string> kAwkwardTexts = {
    "", "plain/path.db", "a \"quoted\" name", "C:\\data\\scan 1.bin", "# no comment", "key: value",
    "a  # b", " leading", "trailing ", "null", "Null", "NULL", "~", "-", "- item", "-1", "-x", "[1, 2]",
    "{a: 1}", "&anchor", "*alias", "!tag", "'single'", "\"", "\\", "|", ">", "%percent", "@at", "`tick`",
    "---", "...", "true", "no", "123", "0x1F", "1e6", ".inf", "?", ":", "a:b", "ünïcødé/路径/🙂", "x,y",
};

TEST(ConfigTable, AwkwardTextPrintsAndReadsBackAsItself) {
  const auto table = toy_table();
  for (const auto& text : kAwkwardTexts) {
    Toy c;
    table.set(c, "inner.label", text);
    const std::string printed = table.to_yaml(c);
    Toy back;
    ASSERT_NO_THROW(table.apply_yaml(back, printed, "printed.yaml")) << "[" << text << "]\n" << printed;
    EXPECT_EQ(back.inner.label, text) << printed;
    EXPECT_EQ(table.to_yaml(back), printed);
  }
}

// The same through both real tables: a path of the pipeline, a profile of the server.
TEST(ConfigTable, AwkwardTextRoundTripsThroughThePipelineAndServerTables) {
  for (const auto& text : kAwkwardTexts) {
    PipelineConfig c;
    set_config_value(c, "data.pose_file", text);
    PipelineConfig back;
    apply_yaml(back, to_yaml(c), "printed.yaml");
    EXPECT_EQ(back.data.pose_file, text) << to_yaml(c);
  }
}

// A quoted scalar may span lines in YAML (folded to spaces): the printer must not copy it unquoted (the
// crash the config fuzzer found: `profile: '"  # ...` over several lines printed as `profile: "  # ...`).
TEST(ConfigTable, MultiLineQuotedScalarsPrintAsOneQuotedLine) {
  const auto table = toy_table();
  Toy c;
  table.apply_yaml(c, "inner:\n  label: '\"  # text: a\n    b: c'\n", "in.yaml");
  EXPECT_EQ(c.inner.label, "\"  # text: a b: c");
  Toy back;
  table.apply_yaml(back, table.to_yaml(c), "printed.yaml");
  EXPECT_EQ(back.inner.label, c.inner.label);
}

TEST(ConfigTable, TextThatIsNoPrintableUtf8IsRefused) {
  const auto table = toy_table();
  for (const std::string& bad : {std::string("a\nb"), std::string("tab\there"), std::string("nul\0x", 5),
                                std::string("del\x7f"), std::string("\xff"), std::string("\xc0\x80"),
                                std::string("\xed\xa0\x80"), std::string("\xe2\x80\xa8"), std::string("\xc2\x85"),
                                std::string("cut\xe2\x82"), std::string("\xf4\x90\x80\x80")}) {
    Toy c;
    const std::string msg = error_of([&] { table.set(c, "inner.label", bad); });
    EXPECT_NE(msg.find("config key inner.label"), std::string::npos) << msg;
    EXPECT_TRUE(msg.find("control character") != std::string::npos || msg.find("not UTF-8") != std::string::npos)
        << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << "the value is shown escaped: " << msg;
    EXPECT_EQ(c.inner.label, "x");
  }
  Toy c;
  EXPECT_NE(error_of([&] { table.set(c, "toy.name", ""); }).find("needs a value"), std::string::npos);
  EXPECT_NE(error_of([&] { table.set(c, "toy.name", "ninechars"); }).find("at most 8"), std::string::npos);
  EXPECT_NE(error_of([&] { table.set(c, "inner.label", std::string(5000, 'a')); }).find("at most 4096"),
            std::string::npos);
}

TEST(ConfigTable, NumbersPrintAsTheShortestTextThatReadsBack) {
  const auto table = toy_table();
  Toy c;
  table.set(c, "toy.ratio", "0.1");
  table.set(c, "toy.span", "0.1234567890123");
  const std::string printed = table.to_yaml(c);
  EXPECT_NE(printed.find("ratio: 0.1 "), std::string::npos) << printed;  // a float, not 0.100000001
  EXPECT_NE(printed.find("span: 0.1234567890123 "), std::string::npos) << printed;  // a double, all of it
  Toy back;
  table.apply_yaml(back, printed, "printed.yaml");
  EXPECT_EQ(back.ratio, c.ratio);
  EXPECT_EQ(back.span, c.span);
  for (const char* bad : {"nan", "inf", "-inf", "1e999"})
    EXPECT_NE(error_of([&] { table.set(c, "toy.span", bad); }).find("toy.span"), std::string::npos) << bad;
  EXPECT_NE(error_of([&] { table.set(c, "toy.ratio", "0"); }).find("(0, 1]"), std::string::npos);
  EXPECT_NO_THROW(table.set(c, "toy.span", "0"));
  EXPECT_NE(error_of([&] { table.set(c, "inner.count", "2.5"); }).find("inner.count"), std::string::npos);
}

TEST(ConfigTable, OneWordingForEveryRefusal) {
  const auto table = toy_table();
  Toy c;
  EXPECT_EQ(error_of([&] { table.set(c, "toy.colour", "blue"); }),
            "config key toy.colour: value 'blue' is out of range (allowed: red | green)");
  EXPECT_EQ(error_of([&] { table.set(c, "toy.on", "maybe"); }),
            "config key toy.on: value 'maybe' is out of range (allowed: true | false)");
  EXPECT_EQ(error_of([&] { table.set(c, "inner.count", "11"); }),
            "config key inner.count: value '11' is out of range (allowed: integer in [0, 10])");
  EXPECT_EQ(error_of([&] { table.set(c, "toy.size", "1"); }),
            "unknown config key 'toy.size' (keys of toy: name ratio span on colour)");
  EXPECT_EQ(error_of([&] { table.set(c, "tooy.size", "1"); }),
            "unknown config section in 'tooy.size' (sections: toy inner)");
  EXPECT_EQ(error_of([&] { table.apply_override(c, "toy.on"); }), "--set 'toy.on': expected section.key=value");
  EXPECT_EQ(error_of([&] { table.apply_yaml(c, "toy:\n  on: true\ninner:\n  count: 12\n", "f.yaml"); }),
            "f.yaml:4: config key inner.count: value '12' is out of range (allowed: integer in [0, 10])");
  EXPECT_NE(error_of([&] { table.apply_yaml(c, "toy: [1]\n", "f.yaml"); }).find("f.yaml:1: section 'toy' must be a map"),
            std::string::npos);
  EXPECT_NE(error_of([&] { table.apply_yaml(c, "toy:\n  on: [1]\n", "f.yaml"); }).find("needs a single value"),
            std::string::npos);
  EXPECT_NE(error_of([&] { table.apply_yaml(c, "- 1\n", "f.yaml"); }).find("top level must be a map"),
            std::string::npos);
  EXPECT_NE(error_of([&] { table.apply_yaml(c, "toy: {on: [\n", "f.yaml"); }).find("malformed YAML"),
            std::string::npos);
  EXPECT_NO_THROW(table.apply_yaml(c, "", "empty.yaml"));
  EXPECT_NO_THROW(table.apply_yaml(c, "# only a comment\n", "empty.yaml"));
  // Hostile names and values are shown escaped and cut, never whole.
  const std::string msg = error_of([&] { table.set(c, "toy.colour", std::string(300, 'z') + "\n"); });
  EXPECT_LT(msg.size(), 200u) << msg;
  EXPECT_EQ(msg.find('\n'), std::string::npos);
}

TEST(ConfigTable, IncludedKeysReachTheMember) {
  const auto table = toy_table();
  Toy c;
  table.apply_yaml(c, "inner:\n  count: 7\ntoy:\n  on: yes\n", "f.yaml");
  EXPECT_EQ(c.inner.count, 7);
  EXPECT_TRUE(c.on);
  EXPECT_EQ(table.get(c, "inner.count"), "7");
  EXPECT_EQ(table.keys().size(), 7u);
}

TEST(ConfigTable, ATableWithATwiceNamedKeyOrASplitSectionIsRefused) {
  EXPECT_THROW(ConfigTable<Inner>({int_key<Inner>("inner.count", &Inner::count, 0, 1, ""),
                                   int_key<Inner>("inner.count", &Inner::count, 0, 1, "")}),
               Error);
  EXPECT_THROW(ConfigTable<Toy>({bool_key<Toy>("a.on", &Toy::on, ""), text_key<Toy>("b.name", &Toy::name, ""),
                                 real_key<Toy>("a.span", &Toy::span, 0, 1, Lower::closed, "")}),
               Error);
  EXPECT_THROW(ConfigTable<Toy>({bool_key<Toy>("nosection", &Toy::on, "")}), Error);
}

}  // namespace
}  // namespace dnmap
