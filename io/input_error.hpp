#pragma once
// Bad input that the user can fix: the message names the file, key or line
// and what was expected. The command line turns it into exit status 2.
#include <stdexcept>
#include <string>

namespace plugflow {

struct InputError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

}  // namespace plugflow
