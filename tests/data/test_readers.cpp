// The readers on hand-made files: every malformed input is rejected with the exact line and column,
// every harmless variant parses to the same values as the clean file, and the OpenACC layout and the
// swapped-columns check work.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "data/readers.h"
#include "data_test_util.h"

namespace racer {
namespace {

using test::expect_input_error;
using test::fixture;
using test::join_lines;
using test::split_lines;

std::string clean_text() { return read_file(fixture("pair_clean.csv")); }
std::vector<std::string> clean_lines() { return split_lines(clean_text()); }

// The clean pair file with 1-based line `line` replaced.
std::string with_line(std::size_t line, const std::string& replacement) {
  auto lines = clean_lines();
  lines.at(line - 1) = replacement;
  return join_lines(lines);
}

void expect_pair_error(const std::string& text, std::size_t line, const std::string& field, const std::string& what) {
  expect_input_error([&] { parse_trajectory_text(text, "bad.csv"); }, line, field, what);
}

// ---------------------------------------------------------------------------------------------
// Malformed files: one per failure mode.

TEST(ReadersReject, MissingColumn) {
  auto lines = clean_lines();
  for (auto& l : lines) l = l.substr(0, l.rfind(','));
  expect_pair_error(join_lines(lines), 1, "spacing_m", "missing required column 'spacing_m'");
}

TEST(ReadersReject, DuplicateColumn) {
  auto lines = clean_lines();
  lines[0] += ",follower_speed_mps";
  for (std::size_t i = 1; i < lines.size(); ++i) lines[i] += ",1.0";
  expect_pair_error(join_lines(lines), 1, "follower_speed_mps", "duplicate column 'follower_speed_mps' (columns 3 and 5)");
}

TEST(ReadersReject, NonNumericText) {
  expect_pair_error(with_line(5, "0.3,abc,10.600,20.510"), 5, "lead_speed_mps", "'abc' is not a number");
}

TEST(ReadersReject, NumberWithTrailingGarbage) {
  expect_pair_error(with_line(6, "0.4,12.000,10.800m,20.640"), 6, "follower_speed_mps", "'10.800m' is not a number");
}

TEST(ReadersReject, NaN) {
  expect_pair_error(with_line(4, "0.2,12.000,10.400,NaN"), 4, "spacing_m", "'NaN' is not a finite number");
}

TEST(ReadersReject, Infinity) {
  expect_pair_error(with_line(7, "0.5,12.000,-inf,20.750"), 7, "follower_speed_mps", "'-inf' is not a finite number");
}

TEST(ReadersReject, EmptyField) {
  expect_pair_error(with_line(4, "0.2,12.000,,20.360"), 4, "follower_speed_mps", "empty value");
}

TEST(ReadersReject, MissingValueWord) {
  expect_pair_error(with_line(3, "0.1,NA,10.200,20.190"), 3, "lead_speed_mps", "missing value 'NA'");
}

TEST(ReadersReject, EmptyFile) {
  expect_pair_error("", 1, "", "empty file");
  expect_pair_error("\n  \n\r\n", 1, "", "empty file");
}

TEST(ReadersReject, HeaderOnly) {
  expect_pair_error("time_s,lead_speed_mps,follower_speed_mps,spacing_m\n", 1, "", "no data rows after the header");
}

TEST(ReadersReject, TooFewRows) {
  auto lines = clean_lines();
  lines.resize(3);
  expect_pair_error(join_lines(lines), 1, "", "only 2 data row(s)");
}

TEST(ReadersReject, ExtraField) {
  expect_pair_error(with_line(6, "0.4,12.000,10.800,20.640,7"), 6, "", "wrong number of fields: 5 where the header (line 1) has 4");
}

TEST(ReadersReject, MissingFieldInTheMiddle) {
  const std::string text = with_line(8, "0.6,12.000,11.200");
  expect_pair_error(text, 8, "spacing_m", "wrong number of fields: 3");
  try {
    parse_trajectory_text(text, "bad.csv");
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()).find("truncated"), std::string::npos) << "only the last line is 'truncated'";
  }
}

TEST(ReadersReject, TruncatedLastLine) {
  std::string text = clean_text();
  text.resize(text.rfind(',') - 3);  // "1.1,12.000,12.2" with no newline: the write was cut off
  expect_pair_error(text, 13, "spacing_m", "(truncated last line?)");
}

TEST(ReadersReject, DuplicateTime) {
  expect_pair_error(with_line(6, "0.3,12.000,10.800,20.640"), 6, "time_s", "duplicate time 0.3 s (same as line 5)");
}

TEST(ReadersReject, BackwardsTime) {
  expect_pair_error(with_line(6, "0.25,12.000,10.800,20.640"), 6, "time_s", "time goes backwards: 0.25 s after 0.3 s");
}

TEST(ReadersReject, MissingRowIsAnIrregularStep) {
  auto lines = clean_lines();
  lines.erase(lines.begin() + 6);  // drops t = 0.5 (line 7): line 7 now holds t = 0.6
  expect_pair_error(join_lines(lines), 7, "time_s", "irregular time step 0.2 s (from 0.4 s on line 6)");
}

TEST(ReadersReject, JitteredTimeStep) {
  expect_pair_error(with_line(7, "0.51,12.000,11.000,20.750"), 7, "time_s", "irregular time step 0.11 s");
}

TEST(ReadersReject, SpeedTooHigh) {
  expect_pair_error(with_line(9, "0.7,80.0,11.400,20.910"), 9, "lead_speed_mps", "implausible speed 80 m/s");
}

TEST(ReadersReject, NegativeSpeedBeyondNoise) {
  expect_pair_error(with_line(10, "0.8,12.000,-1.0,20.960"), 10, "follower_speed_mps", "negative speed -1 m/s");
}

TEST(ReadersReject, ZeroSpacing) {
  expect_pair_error(with_line(3, "0.1,12.000,10.200,0"), 3, "spacing_m", "implausible spacing 0 m");
}

TEST(ReadersReject, SpacingTooLarge) {
  expect_pair_error(with_line(3, "0.1,12.000,10.200,1500"), 3, "spacing_m", "implausible spacing 1500 m (above the maximum 1000 m");
}

TEST(ReadersReject, HugeValues) {
  expect_pair_error(with_line(5, "0.3,12.000,10.600,1e300"), 5, "spacing_m", "implausible spacing 1e+300 m");
  expect_pair_error(with_line(2, "1e300,12.000,10.000,20.000"), 2, "time_s", "implausible time 1e+300 s");
  expect_pair_error(with_line(5, "0.3,1e400,10.600,20.510"), 5, "lead_speed_mps", "'1e400' is out of the range of a double");
}

TEST(ReadersReject, NoHeader) {
  auto lines = clean_lines();
  lines.erase(lines.begin());
  expect_pair_error(join_lines(lines), 1, "time_s", "no header with a time column");
}

TEST(ReadersReject, MisspelledHeader) {
  expect_pair_error(with_line(1, "t,lead_speed_mps,follower_speed_mps,spacing_m"), 1, "time_s", "no header with a time column");
}

TEST(ReadersReject, JunkBeforeHeader) {
  expect_pair_error("exported by tool X\n" + clean_text(), 1, "", "unexpected line before the header (line 2)");
}

TEST(ReadersReject, UnterminatedQuote) {
  expect_pair_error(with_line(3, "0.1,\"12.000,10.200,20.190"), 3, "", "unterminated quoted field");
}

TEST(ReadersReject, LinkOutOfRange) {
  expect_input_error([] { parse_trajectory_text(clean_text(), "pair.csv", {}, 1); }, 1, "", "link 1 does not exist");
  expect_input_error([] { parse_trajectory_text(clean_text(), "pair.csv", {}, -1); }, 0, "", "link -1 does not exist");
}

TEST(ReadersReject, PlatoonMissingGap) {
  auto lines = split_lines(read_file(fixture("platoon3_clean.csv")));
  for (auto& l : lines) l = l.substr(0, l.rfind(','));
  expect_input_error([&] { parse_platoon_text(join_lines(lines), "p.csv"); }, 1, "gap12_m", "missing required column 'gap12_m'");
  // The first link alone does not need gap12_m.
  EXPECT_NO_THROW(parse_trajectory_text(join_lines(lines), "p.csv", {}, 0));
}

TEST(ReadersReject, FileErrorsNameThePath) {
  const auto path = fixture("does_not_exist.csv");
  try {
    read_trajectory(path);
    FAIL() << "no error for a missing file";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), path.string());
  }
}

// ---------------------------------------------------------------------------------------------
// Swapped leader and follower.

std::string swap_pair_header(const std::string& text) {
  auto lines = split_lines(text);
  lines[0] = "time_s,follower_speed_mps,lead_speed_mps,spacing_m";
  return join_lines(lines);
}

TEST(ReadersSwapped, CleanFixtureRejected) {
  expect_pair_error(swap_pair_header(clean_text()), 1, "lead_speed_mps",
                    "the lead and follower speed columns look swapped: 'lead_speed_mps' and 'follower_speed_mps'");
}

TEST(ReadersSwapped, CheckCanBeTurnedOff) {
  ReadOptions o;
  o.check_kinematics = false;
  const Trajectory tr = parse_trajectory_text(swap_pair_header(clean_text()), "x.csv", o);
  EXPECT_DOUBLE_EQ(tr.vl[1], 10.2);  // loaded as labelled
}

// A 60 s noisy drive (deterministic LCG noise, like GNSS data): the check must tell the orientations
// apart with noise on every value, not only on clean arithmetic.
std::string noisy_drive(bool swapped) {
  std::uint64_t state = 12345;
  auto noise = [&state] {
    state = state * 6364136223846793005ULL + 1442695040888963407ULL;
    return static_cast<double>(state >> 11) / 9007199254740992.0 - 0.5;  // uniform [-0.5, 0.5)
  };
  std::string text = swapped ? "time_s,follower_speed_mps,lead_speed_mps,spacing_m\n"
                             : "time_s,lead_speed_mps,follower_speed_mps,spacing_m\n";
  double v = 10.0, s = 20.0;
  for (int i = 0; i < 600; ++i) {
    const double t = 0.1 * i;
    const double vl = 10.0 + 2.0 * std::sin(0.3 * t);
    const double a = 0.3 * (s - 5.0 - 1.5 * v) + 0.6 * (vl - v);
    char buf[128];
    std::snprintf(buf, sizeof buf, "%.1f,%.3f,%.3f,%.3f\n", t, vl + 0.1 * noise(), v + 0.1 * noise(), s + 0.2 * noise());
    text += buf;
    s += (vl - v) * 0.1;
    v += a * 0.1;
  }
  return text;
}

TEST(ReadersSwapped, NoisyDrive) {
  const Trajectory ok = parse_trajectory_text(noisy_drive(false), "drive.csv");
  const KinematicCheck k = check_kinematics(ok);
  EXPECT_GT(k.ratio, 3.0) << "as given " << k.rms_as_given << " swapped " << k.rms_swapped;
  EXPECT_FALSE(k.looks_swapped());
  expect_pair_error(noisy_drive(true), 1, "lead_speed_mps", "look swapped");
}

TEST(ReadersSwapped, PlatoonLinkNamesItsColumns) {
  auto lines = split_lines(read_file(fixture("platoon3_clean.csv")));
  lines[0] = "time_s,v0_mps,v2_mps,v1_mps,gap01_m,gap12_m";  // v1 and v2 swapped: link 1 is reversed
  expect_input_error([&] { parse_trajectory_text(join_lines(lines), "p.csv", {}, 1); }, 1, "v1_mps",
                     "'v1_mps' and 'v2_mps'");
}

TEST(ReadersSwapped, NoSignalNeverFires) {
  // Both cars at the same constant speed: nothing to tell the orientations apart, so no verdict.
  std::string text = "time_s,lead_speed_mps,follower_speed_mps,spacing_m\n";
  for (int i = 0; i < 50; ++i) text += std::to_string(0.1 * i) + ",10,10,25\n";
  const Trajectory tr = parse_trajectory_text(text, "flat.csv");
  EXPECT_FALSE(check_kinematics(tr).looks_swapped());
}

// ---------------------------------------------------------------------------------------------
// Accepted variants parse to the clean file's values.

void expect_same(const Trajectory& a, const Trajectory& b) {
  EXPECT_EQ(a.t, b.t);
  EXPECT_EQ(a.vl, b.vl);
  EXPECT_EQ(a.v, b.v);
  EXPECT_EQ(a.s, b.s);
  EXPECT_EQ(a.dt, b.dt);
}

TEST(ReadersAccept, CleanFileValues) {
  const Trajectory tr = read_trajectory(fixture("pair_clean.csv"));
  ASSERT_EQ(tr.size(), 12u);
  EXPECT_EQ(tr.source, fixture("pair_clean.csv").string());
  EXPECT_NEAR(tr.dt, 0.1, 1e-12);
  EXPECT_DOUBLE_EQ(tr.t[3], 0.3);
  EXPECT_DOUBLE_EQ(tr.vl[3], 12.0);
  EXPECT_DOUBLE_EQ(tr.v[3], 10.6);
  EXPECT_DOUBLE_EQ(tr.s[3], 20.51);
  EXPECT_DOUBLE_EQ(tr.s[11], 20.99);
  EXPECT_DOUBLE_EQ(tr.r(0), 2.0);
}

TEST(ReadersAccept, LineEndingsBomAndBlankLines) {
  const Trajectory clean = parse_trajectory_text(clean_text(), "c.csv");
  const auto lines = clean_lines();
  expect_same(clean, parse_trajectory_text(join_lines(lines, "\r\n"), "crlf.csv"));
  expect_same(clean, parse_trajectory_text(join_lines(lines, "\r"), "cr.csv"));
  expect_same(clean, parse_trajectory_text("\xEF\xBB\xBF" + join_lines(lines, "\r\n"), "bom.csv"));
  expect_same(clean, parse_trajectory_text(clean_text() + "\n\n  \n\r\n", "trailing.csv"));
  std::string no_final_newline = clean_text();
  no_final_newline.pop_back();
  expect_same(clean, parse_trajectory_text(no_final_newline, "nofinal.csv"));
}

TEST(ReadersAccept, ErrorsKeepFileLineNumbersWithBlankAndCommentLines) {
  auto lines = clean_lines();
  lines.insert(lines.begin() + 1, "# exported 2024-01-01");
  lines.insert(lines.begin() + 3, "");
  // line 6 of this file is the clean file's line 4 (t = 0.2)
  lines[5] = "0.2,12.000,10.400,oops";
  expect_pair_error(join_lines(lines, "\r\n"), 6, "spacing_m", "'oops' is not a number");
}

TEST(ReadersAccept, ExtraAndReorderedColumns) {
  const Trajectory clean = parse_trajectory_text(clean_text(), "c.csv");
  auto lines = clean_lines();
  std::vector<std::string> out{"spacing_m,note,follower_speed_mps,time_s,lead_speed_mps,"};
  for (std::size_t i = 1; i < lines.size(); ++i) {
    const auto f = split_lines([&] {
      std::string s = lines[i];
      for (char& c : s) c = c == ',' ? '\n' : c;
      return s;
    }());
    out.push_back(f[3] + ",free text," + f[2] + "," + f[0] + "," + f[1] + ",");
  }
  expect_same(clean, parse_trajectory_text(join_lines(out), "reordered.csv"));
}

TEST(ReadersAccept, QuotedFieldsAndSpaces) {
  const Trajectory clean = parse_trajectory_text(clean_text(), "c.csv");
  auto lines = clean_lines();
  for (std::size_t i = 0; i < lines.size(); ++i) {
    std::string q = "\"";
    for (char c : lines[i]) q += c == ',' ? std::string("\" , \"") : std::string(1, c);
    lines[i] = q + "\"";
  }
  expect_same(clean, parse_trajectory_text(join_lines(lines), "quoted.csv"));
}

TEST(ReadersAccept, LeadingPlusSign) {
  const Trajectory tr = parse_trajectory_text(with_line(2, "+0.0,+12.000,10.000,+20.000"), "plus.csv");
  EXPECT_DOUBLE_EQ(tr.s[0], 20.0);
}

TEST(ReadersAccept, StandstillNoiseClippedToZero) {
  // Follower stopped (Doppler speeds scatter around 0), leader pulling away at 2 m/s.
  std::string text = "time_s,lead_speed_mps,follower_speed_mps,spacing_m\n";
  const double noise[] = {-0.2, 0.1, -0.05, 0.0, -0.3, 0.05, -0.1, 0.0, 0.02, -0.15};
  for (int i = 0; i < 30; ++i) {
    char buf[96];
    std::snprintf(buf, sizeof buf, "%.1f,2.000,%.3f,%.3f\n", 0.1 * i, noise[i % 10], 10.0 + 0.2 * i);
    text += buf;
  }
  const Trajectory tr = parse_trajectory_text(text, "stop.csv");
  EXPECT_EQ(tr.v[0], 0.0);
  EXPECT_EQ(tr.v[4], 0.0);
  EXPECT_DOUBLE_EQ(tr.v[1], 0.1);
  for (double x : tr.v) EXPECT_GE(x, 0.0);
}

// ---------------------------------------------------------------------------------------------
// Robustness: any damage gives a parse or an InputError with a line inside the file, never a crash,
// a hang or another exception type.

TEST(ReadersRobust, RandomDamage) {
  const std::string clean = read_file(fixture("openacc_sample.csv"));
  const std::size_t lines_in_file = split_lines(clean).size();
  std::uint64_t state = 42;
  auto next = [&state](std::size_t n) {
    state = state * 6364136223846793005ULL + 1442695040888963407ULL;
    return static_cast<std::size_t>((state >> 33) % n);
  };
  static constexpr char kAlphabet[] = ",.\"\r\n#-+e0123456789 x\0";  // ends with an explicit NUL byte
  const std::string alphabet(kAlphabet, sizeof kAlphabet - 1);
  int rejected = 0;
  for (int trial = 0; trial < 3000; ++trial) {
    std::string text = clean;
    const int edits = 1 + static_cast<int>(next(3));
    for (int e = 0; e < edits && !text.empty(); ++e) {
      const std::size_t at = next(text.size());
      switch (next(4)) {
        case 0: text[at] = alphabet[next(alphabet.size())]; break;
        case 1: text.erase(at, 1 + next(20)); break;
        case 2: text.insert(at, 1, alphabet[next(alphabet.size())]); break;
        default: text.resize(at); break;
      }
    }
    try {
      const Platoon p = parse_platoon_text(text, "damaged.csv");
      EXPECT_GE(p.size(), 3u);
    } catch (const InputError& err) {
      ++rejected;
      EXPECT_LE(err.line(), lines_in_file + 30) << err.what();  // inserted newlines add lines
      EXPECT_EQ(err.file(), "damaged.csv");
    }
  }
  std::printf("random damage: %d of 3000 rejected\n", rejected);
  EXPECT_GT(rejected, 1000);  // most damage is caught, not silently accepted
}

// ---------------------------------------------------------------------------------------------
// Formats.

TEST(ReadersFormats, Detect) {
  EXPECT_EQ(detect_format(fixture("pair_clean.csv")), CsvFormat::kPair);
  EXPECT_EQ(detect_format(fixture("platoon3_clean.csv")), CsvFormat::kPlatoon3);
  EXPECT_EQ(detect_format(fixture("openacc_sample.csv")), CsvFormat::kOpenAcc);
  EXPECT_EQ(to_string(CsvFormat::kOpenAcc), "openacc");
}

TEST(ReadersFormats, Platoon3) {
  const Platoon p = read_platoon(fixture("platoon3_clean.csv"));
  ASSERT_EQ(p.followers(), 2u);
  ASSERT_EQ(p.size(), 12u);
  EXPECT_DOUBLE_EQ(p.speed[2][10], 10.0);  // v2 = 11 - t at t = 1.0
  EXPECT_DOUBLE_EQ(p.gap[1][10], 15.5);    // 15 - t + 1.5 t^2
  const Trajectory link1 = read_trajectory(fixture("platoon3_clean.csv"), {}, 1);
  EXPECT_EQ(link1.vl, p.speed[1]);
  EXPECT_EQ(link1.v, p.speed[2]);
  EXPECT_EQ(link1.s, p.gap[1]);
  // A pair file is a platoon with one follower.
  EXPECT_EQ(read_platoon(fixture("pair_clean.csv")).followers(), 1u);
}

TEST(ReadersFormats, OpenAccPairs) {
  const auto path = fixture("openacc_sample.csv");
  const Trajectory l0 = read_trajectory(path, {}, 0);
  ASSERT_EQ(l0.size(), 15u);
  EXPECT_DOUBLE_EQ(l0.t[0], 0.2);
  EXPECT_NEAR(l0.dt, 0.1, 1e-12);
  EXPECT_DOUBLE_EQ(l0.vl[0], 11.0);  // Speed1
  EXPECT_DOUBLE_EQ(l0.v[0], 11.2);   // Speed2
  EXPECT_DOUBLE_EQ(l0.s[0], 15.0);   // IVS1
  EXPECT_DOUBLE_EQ(l0.vl[2], 10.9);
  EXPECT_DOUBLE_EQ(l0.s[2], 14.95);  // 15 - 0.2 tau - 0.25 tau^2 at tau = 0.2
  const Trajectory l1 = read_trajectory(path, {}, 1);
  EXPECT_EQ(l1.vl, l0.v);            // Speed2 leads the second link
  EXPECT_DOUBLE_EQ(l1.v[1], 11.36);  // Speed3 (its unused GNSS columns are empty on row 1)
  EXPECT_DOUBLE_EQ(l1.s[1], 11.982);  // IVS2
  const Platoon p = read_platoon(path);
  EXPECT_EQ(p.followers(), 2u);
  EXPECT_EQ(p.speed[0], l0.vl);
  EXPECT_EQ(p.gap[1], l1.s);
}

TEST(ReadersFormats, OpenAccErrors) {
  const auto lines = split_lines(read_file(fixture("openacc_sample.csv")));
  ASSERT_EQ(lines[6].substr(0, 5), "Time,");  // the header is line 7, after a comment and metadata
  auto no_ivs1 = lines;
  no_ivs1[6].replace(no_ivs1[6].find("IVS1"), 4, "XIVS");
  expect_input_error([&] { parse_trajectory_text(join_lines(no_ivs1), "acc.csv", {}, 0); }, 7, "IVS1",
                     "missing required column 'IVS1'");
  expect_input_error([&] { parse_trajectory_text(join_lines(lines), "acc.csv", {}, 2); }, 7, "Speed4",
                     "missing required column 'Speed4'");
  auto hole = lines;  // a GNSS dropout in a column that is used
  hole[9].replace(hole[9].find(",11.2000,"), 9, ",,");
  expect_input_error([&] { parse_trajectory_text(join_lines(hole), "acc.csv", {}, 0); }, 10, "Speed2", "empty value");
  // Speed2 is in both links, so link 1 fails too; a hole in Speed1 only concerns link 0.
  expect_input_error([&] { parse_trajectory_text(join_lines(hole), "acc.csv", {}, 1); }, 10, "Speed2", "empty value");
  auto lead_hole = lines;
  lead_hole[9].replace(lead_hole[9].find(",10.9000,"), 9, ",,");
  expect_input_error([&] { parse_trajectory_text(join_lines(lead_hole), "acc.csv", {}, 0); }, 10, "Speed1",
                     "empty value");
  EXPECT_NO_THROW(parse_trajectory_text(join_lines(lead_hole), "acc.csv", {}, 1));
  // Found by fuzz_readers: a header whose Speed2 (or IVS1) is damaged leaves a chain of the leader
  // alone; read as a platoon it came back with no follower at all (Platoon promises >= 1), now it
  // names the column that is missing.
  auto no_speed2 = lines;
  no_speed2[6].replace(no_speed2[6].find("Speed2"), 6, "Speed?");
  expect_input_error([&] { parse_platoon_text(join_lines(no_speed2), "acc.csv"); }, 7, "Speed2",
                     "missing required column 'Speed2'");
  expect_input_error([&] { parse_platoon_text(join_lines(no_ivs1), "acc.csv"); }, 7, "IVS1",
                     "missing required column 'IVS1'");
}

}  // namespace
}  // namespace racer
