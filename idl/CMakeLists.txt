# The wire: IDL types generated for each enabled vendor.
