#include "dnmap/transport/dds_config.hpp"

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>

#include "dnmap/types.hpp"

namespace dnmap::transport {
namespace {

namespace fs = std::filesystem;

std::optional<std::string> getenv_nonempty(const char* name) {
  const char* v = std::getenv(name);
  if (v == nullptr || *v == '\0') return std::nullopt;
  return std::string(v);
}

bool is_file_spec(const std::string& profile) {
  return profile.find('/') != std::string::npos ||
         (profile.size() > 4 && profile.compare(profile.size() - 4, 4, ".xml") == 0);
}

int parse_domain(const std::string& text, const std::string& what) {
  const bool digits = !text.empty() && text.size() <= 3 &&
                      std::all_of(text.begin(), text.end(), [](char ch) { return ch >= '0' && ch <= '9'; });
  const int v = digits ? std::stoi(text) : -1;
  if (v < 0 || v > 232) throw Error(what + " must be an integer in [0, 232], got '" + text + "'");
  return v;
}

// The configuration for one profile file of `vendor`.
void use_file(ParticipantConfig& c, const std::string& file) {
  c.profile_file = file;
  if (c.vendor == Vendor::fastdds) c.fastdds_profile = fastdds_participant_profile(file);
}

}  // namespace

DdsEnvironment DdsEnvironment::current() {
  return {getenv_nonempty("FASTRTPS_DEFAULT_PROFILES_FILE"), getenv_nonempty("CYCLONEDDS_URI"),
          getenv_nonempty("ROS_DOMAIN_ID")};
}

std::vector<std::string> profile_names(Vendor vendor, const std::string& profile_dir) {
  std::vector<std::string> names;
  const std::string prefix = std::string(vendor_name(vendor)) + "-";
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(profile_dir, ec)) {
    const std::string f = entry.path().filename().string();
    if (f.size() > prefix.size() + 4 && f.starts_with(prefix) && f.ends_with(".xml"))
      names.push_back(f.substr(prefix.size(), f.size() - prefix.size() - 4));
  }
  std::sort(names.begin(), names.end());
  return names;
}

std::string fastdds_participant_profile(const std::string& xml_file) {
  std::ifstream in(xml_file);
  if (!in) throw Error("fastdds: cannot read profile file " + xml_file);
  std::stringstream text;
  text << in.rdbuf();
  const std::string s = text.str();
  static const std::regex participant(R"(<participant\b([^>]*)>)");
  static const std::regex name(R"rx(profile_name\s*=\s*"([^"]*)")rx");
  static const std::regex is_default(R"rx(is_default_profile\s*=\s*"true")rx");
  std::string first;
  for (auto it = std::sregex_iterator(s.begin(), s.end(), participant); it != std::sregex_iterator(); ++it) {
    const std::string attrs = (*it)[1];
    std::smatch m;
    if (!std::regex_search(attrs, m, name)) continue;
    if (std::regex_search(attrs, is_default)) return m[1];
    if (first.empty()) first = m[1];
  }
  if (first.empty()) throw Error("fastdds: profile file " + xml_file + " defines no participant profile");
  return first;
}

ResolvedDds resolve_dds(const DdsOptions& o, const DdsEnvironment& env, const std::string& option_name) {
  ResolvedDds r;
  ParticipantConfig& c = r.config;
  c.vendor = o.vendor;

  if (o.domain) {
    if (*o.domain < 0 || *o.domain > 232) throw Error("the DDS domain must be in [0, 232]");
    c.domain_id = *o.domain;
    r.domain_source = "option";
  } else if (env.ros_domain_id) {
    c.domain_id = parse_domain(*env.ros_domain_id, "ROS_DOMAIN_ID");
    r.domain_source = "ROS_DOMAIN_ID";
  } else {
    c.domain_id = 0;
    r.domain_source = "default";
  }

  const std::string dir = o.profile_dir.empty() ? default_profile_dir() : o.profile_dir;
  const std::optional<std::string>& vendor_env =
      o.vendor == Vendor::fastdds ? env.fastdds_profiles_file : env.cyclonedds_uri;
  std::string profile = o.profile;
  if (profile.empty() && !o.profile_dir.empty()) profile = "loopback";  // the legacy folder option
  if (!profile.empty()) {
    r.profile_source = option_name + " " + profile;
    if (is_file_spec(profile)) {
      if (!fs::is_regular_file(profile)) throw Error(option_name + ": no profile file " + profile);
      use_file(c, fs::absolute(profile).string());
    } else {
      const std::string file = dir + "/" + vendor_name(o.vendor) + "-" + profile + ".xml";
      if (!fs::is_regular_file(file)) {
        std::string known;
        for (const auto& n : profile_names(o.vendor, dir)) known += (known.empty() ? "" : ", ") + n;
        throw Error(option_name + ": no " + vendor_name(o.vendor) + " profile named '" + profile + "' in " + dir +
                    " (known: " + (known.empty() ? "none" : known) + ")");
      }
      use_file(c, file);
    }
  } else if (vendor_env) {
    r.profile_source = o.vendor == Vendor::fastdds ? "FASTRTPS_DEFAULT_PROFILES_FILE" : "CYCLONEDDS_URI";
    if (o.vendor == Vendor::fastdds) {
      // Fast DDS loads this file itself when its factory starts: participants come from the file's
      // default profile, and loading it a second time would only report every profile as a duplicate.
      if (!fs::is_regular_file(*vendor_env))
        throw Error("FASTRTPS_DEFAULT_PROFILES_FILE names " + *vendor_env + ", which is not a file");
      c.profile_file = *vendor_env;
      c.fastdds_profile.clear();
    } else {
      c.cyclone_config = *vendor_env;  // a URI list or inline XML, handed over as Cyclone would read it
      c.profile_file.clear();
    }
  } else {
    r.profile_source = "default";
    use_file(c, dir + "/" + vendor_name(o.vendor) + "-loopback.xml");
  }

  if (!o.security_dir.empty()) {
    if (o.identity.empty())
      throw Error("--security needs --identity NAME (the identity's folder in " + o.security_dir + ")");
    c.security = security_files(o.security_dir, o.identity);
    r.identity = o.identity;
  } else if (!o.identity.empty()) {
    throw Error("--identity needs --security DIR");
  }
  return r;
}

std::string ResolvedDds::describe() const {
  std::string where;
  if (!config.cyclone_config.empty()) {
    where = "configuration " + config.cyclone_config;
  } else {
    where = "profile " + config.profile_file;
    if (config.vendor == Vendor::fastdds)
      where += config.fastdds_profile.empty() ? " (its default participant profile)"
                                              : " (participant profile " + config.fastdds_profile + ")";
  }
  return std::string(vendor_name(config.vendor)) + " domain " + std::to_string(config.domain_id) + " (" +
         domain_source + "), " + where + " (" + profile_source + ")" +
         (identity.empty() ? "" : ", secured as " + identity);
}

}  // namespace dnmap::transport
