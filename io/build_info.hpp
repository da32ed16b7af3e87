#pragma once
// Which build wrote a file: stamped into logs, dumps and checkpoints.
#include <string>

namespace plugflow {
std::string build_stamp();  // "plugflow 0.1.0 (git abc1234, g++ 12.2.0)"
}
